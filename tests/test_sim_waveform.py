"""LED waveforms: exact exposure integrals against an independent point-sampled reference built
from the line code directly (occjax.protocol.encode_stream), closed forms for tones."""

import numpy as np
import pytest

from occjax.protocol import LineCode, encode_stream
from occjax.sim.waveform import FSOOK, Clock, Constant, Tone


def reference_state(t, led_id, code, offset, t0, packet_phase, phase0):
    """LED on/off at camera times t, written from the definition (not from the code under test)."""
    tau = (t - t0) * (1 + offset)
    k = np.floor(tau * code.symbol_rate_hz).astype(int)
    kmax = int(k.max()) + 2
    sym = encode_stream(led_id, kmax, code, phase=packet_phase)
    f = np.where(sym == 1, code.f1_hz, code.f0_hz)
    start_phase = phase0 + np.concatenate([[0.0], np.cumsum(f / code.symbol_rate_hz)])
    phi = start_phase[k] + f[k] * (tau - k / code.symbol_rate_hz)
    return (phi % 1.0) < 0.5


@pytest.mark.parametrize(
    "rate, offset, exposure",
    [(20.0, 0.0, 1 / 8000), (20.0, 0.0093, 1 / 8000), (23.7, -0.008, 1e-3), (30.0, 0.004, 0.06), (20.0, -0.01, 0.02)],
)
def test_fsook_exposure_integral_matches_point_sampling(rate, offset, exposure):
    code = LineCode(symbol_rate_hz=rate)
    rng = np.random.default_rng(7)
    t0, phase, phase0 = -0.013, 5, 0.37
    wf = FSOOK(13, code, Clock(offset, t0), phase, phase0)
    starts = np.sort(rng.uniform(0.0, 3.0, 12))
    # windows that straddle symbol boundaries on purpose
    bnd = Clock(offset, t0).camera_time(np.array([17.0, 40.0]) / rate)
    starts = np.concatenate([starts, bnd - 0.3 * exposure])
    got = wf.exposure_on_time(starts, exposure)
    n = 200_000
    for s, g in zip(starts, got, strict=True):
        t = s + (np.arange(n) + 0.5) * (exposure / n)
        ref = reference_state(t, 13, code, offset, t0, phase, phase0).mean() * exposure
        edges = 2 * code.f1_hz * exposure * 1.02 + 4  # each on/off edge costs the sampler < one step
        assert abs(g - ref) < edges * exposure / n, (s, g, ref)
    # additivity: two halves make the whole
    half = wf.exposure_on_time(starts, exposure / 2) + wf.exposure_on_time(starts + exposure / 2, exposure / 2)
    np.testing.assert_allclose(half, got, atol=1e-15)


def test_fsook_symbols_follow_the_line_code_and_clock():
    code = LineCode()
    offset, t0 = 0.007, -0.021
    wf = FSOOK(20, code, Clock(offset, t0), packet_phase=3)
    k = np.arange(40)
    np.testing.assert_array_equal(wf.symbol_value(k), encode_stream(20, 40, code, phase=3))
    # symbol k starts at camera time t0 + k / (R (1 + offset))
    t_start = t0 + k / (code.symbol_rate_hz * (1 + offset))
    np.testing.assert_array_equal(wf.symbol_index(t_start + 1e-9), k)
    np.testing.assert_array_equal(wf.symbol_index(t_start - 1e-9), k - 1)
    f = wf.frequency_of_index(k)
    np.testing.assert_allclose(f, np.where(wf.symbol_value(k) == 1, 4000.0, 2000.0) * (1 + offset))


@pytest.mark.parametrize("f_hz, offset", [(1500.0, 0.0), (3000.0, 0.001), (2222.0, -0.01)])
def test_tone_closed_forms(f_hz, offset):
    wf = Tone(f_hz, Clock(offset, 0.004), phase_cycles=0.1)
    period = 1.0 / (f_hz * (1 + offset))  # as the camera sees it
    starts = np.random.default_rng(1).uniform(0, 5, 20)
    # whole periods: exactly half on
    np.testing.assert_allclose(wf.exposure_on_time(starts, 7 * period), 3.5 * period, rtol=1e-9)
    # a half-period window starting where the LED switches on is fully on
    t_on = 0.004 + (np.arange(5) + 0.9) / (f_hz * (1 + offset))  # phase 0.1 + 0.9 = 1.0 -> on edge
    np.testing.assert_allclose(wf.exposure_on_time(t_on, period / 2), period / 2, rtol=1e-7)
    np.testing.assert_allclose(wf.exposure_on_time(t_on + period / 2, period / 2), 0.0, atol=1e-12)


def test_constant_is_always_on():
    np.testing.assert_allclose(Constant().exposure_on_time(np.arange(3.0), 1e-4), 1e-4)

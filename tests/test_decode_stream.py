"""Stream assembly, tracking, tones and row-time estimation."""

import numpy as np
import pytest

from occjax.decode.rowtime import estimate_row_time, row_time_from_lines
from occjax.decode.stream import decode_track
from occjax.decode.tone import nearest_tone, tone_track
from occjax.decode.tracking import Tracker
from occjax.protocol import LineCode, ambiguous_ids, encode_packet, safe_ids
from occjax.testing.stripes import Led, render


def _observe(led_id, code, n_frames, offset, phase_s, fps=20.0, line_s=0.01, p_err=0.0, p_miss=0.0, seed=0):
    """Frame-sampled observations of a transmitter whose symbol clock runs at rate*(1+offset)."""
    rng = np.random.default_rng(seed)
    pkt = encode_packet(led_id, code)
    t = np.arange(n_frames) / fps + line_s
    k = np.floor((t - phase_s) * code.symbol_rate_hz * (1 + offset)).astype(int)
    s = pkt[k % len(pkt)].astype(int)
    flip = rng.random(n_frames) < p_err
    s = np.where(flip, 1 - s, s)
    keep = rng.random(n_frames) >= p_miss
    return t[keep], s[keep]


@pytest.mark.parametrize("framing", ["paper", "robust"])
@pytest.mark.parametrize("offset", [-0.01, -0.005, 0.0, 0.005, 0.01])
def test_clock_offset_streams_decode(framing, offset):
    code = LineCode(framing=framing)
    ids = safe_ids(code)[:12]
    rng = np.random.default_rng(abs(hash((framing, offset))) % 2**32)
    for led_id in ids:
        t, s = _observe(led_id, code, 100, offset, rng.uniform(0, 0.05), p_miss=0.05, seed=led_id)
        r = decode_track(t, s, code, candidate_ids=ids)
        assert r.status == "ok" and r.led_id == led_id, (led_id, r)


@pytest.mark.parametrize("offset", [-0.0093, 0.0041, 0.0099])
def test_long_track_recovers_clock(offset):
    """1000 frames: ~10 symbol slips; the clock offset is recovered and the ID decodes."""
    code = LineCode(framing="robust")
    t, s = _observe(21, code, 1000, offset, 0.031, p_err=0.02, p_miss=0.05, seed=3)
    r = decode_track(t, s, code, candidate_ids=[2, 9, 21, 30])
    assert r.status == "ok" and r.led_id == 21
    assert abs(r.clock_offset - offset) < 5e-4


def test_symbol_errors_tolerated_and_never_silently_wrong():
    code = LineCode(framing="robust")
    n_wrong = n_ok = 0
    for seed in range(40):
        led_id = seed % 32
        t, s = _observe(led_id, code, 60, 0.007, 0.013 * seed, p_err=0.03, seed=seed)
        r = decode_track(t, s, code)
        n_ok += r.status == "ok" and r.led_id == led_id
        n_wrong += r.status == "ok" and r.led_id != led_id
    assert n_wrong == 0 and n_ok >= 36


def test_paper_framing_ambiguous_ids_reported():
    code = LineCode(framing="paper")
    bad = ambiguous_ids(code)
    assert bad  # the paper framing has ambiguous IDs (protocol finds them by enumeration)
    for led_id in bad:
        t, s = _observe(led_id, code, 48, 0.0, 0.01)
        r = decode_track(t, s, code)  # all 32 IDs possible
        assert r.status != "ok" or r.led_id == led_id


def test_insufficient_stream():
    code = LineCode()
    t, s = _observe(3, code, 8, 0.0, 0.0)
    assert decode_track(t, s, code).status == "insufficient"


def test_tracker_follows_moving_leds_and_keeps_ids():
    tr = Tracker()
    rng = np.random.default_rng(0)
    c = np.array([[100.0, 100.0], [300.0, 120.0], [200.0, 400.0]])
    v = rng.normal(0, 4, (3, 2))
    first = None
    for f in range(30):
        pos = c + v * f + rng.normal(0, 0.3, (3, 2))
        keep = [k for k in range(3) if not (k == 1 and f in (10, 11))]  # LED 1 missed twice
        ids = tr.update(f, pos[keep][::-1], np.full(len(keep), 20.0))[::-1]
        if first is None:
            first = ids
        full = dict(zip(keep, ids, strict=True))
        assert all(full[k] == first[k] for k in keep)


def test_tone_identification():
    tones = {1: 1000.0, 2: 1500.0, 3: 2250.0}
    assert nearest_tone([1010.0, 1480.0, 3000.0], tones) == [1, 2, None]
    rng = np.random.default_rng(1)
    r = tone_track(1500 * 1.018 + rng.normal(0, 5, 30), tones)  # 1.8 % oscillator drift
    assert r.status == "ok" and r.led_id == 2 and r.confidence > 0.99
    assert tone_track(1250 + rng.normal(0, 5, 30), tones).status in ("unmatched", "ambiguous")
    close = {1: 1000.0, 2: 1020.0}
    assert tone_track(1010 + rng.normal(0, 2, 30), close).status == "ambiguous"


@pytest.mark.parametrize("row_time_s", [8e-6, 1 / 24000, 7e-5])
@pytest.mark.parametrize("freq_hz", [1000.0, 3000.0])
def test_row_time_estimation(row_time_s, freq_hz):
    if freq_hz * row_time_s > 0.4 or freq_hz * row_time_s * 80 < 1.5:
        pytest.skip("bands alias or fewer than 1.5 periods across the LED")
    rng = np.random.default_rng(int(row_time_s * 1e9))
    frames = [
        render(
            leds=[Led((400 + 5 * k, 300), 40, freq_hz=freq_hz, phase=rng.uniform())],
            row_time_s=row_time_s,
            exposure_s=1e-4 if freq_hz < 2000 else 5e-5,
            t0=0.05 * k,
            seed=k,
            jpeg_quality=80,
        )
        for k in range(4)
    ]
    est = estimate_row_time(frames, freq_hz)
    assert abs(est.row_time_s / row_time_s - 1) < 0.01
    assert 0 < est.sigma_s < 0.02 * row_time_s
    # truth within 5 sigma (sigma is honest, not tiny)
    assert abs(est.row_time_s - row_time_s) < 5 * est.sigma_s + 1e-3 * row_time_s


def test_row_time_from_lines():
    tr = 3.3e-5
    nus = np.array([2000 * tr, 4000 * tr, 4000 * tr * 1.01, 2000 * tr * 0.99])
    t, frac = row_time_from_lines(nus, [2000.0, 4000.0])
    assert abs(t / tr - 1) < 0.01 and frac == 1.0

"""Row read-out time calibration: combination statistics and accuracy on synthetic captures."""

import numpy as np
import pytest

from occjax.calibrate.errors import CalibrationError
from occjax.calibrate.rowtime import calibrate_row_time, combine_row_times


def render_banded_led(
    rng, row_time_s, hz, size=(800, 600), centre=(400, 300), radius=70, exposure_s=1.25e-4, noise_dn=2.0
):
    """Own minimal rolling-shutter frame (independent of occjax.sim): a disc LED whose square wave
    at ``hz`` (duty 0.5, random phase) is integrated exactly over each row's exposure window
    (cumulative on-cycles floor(c) / 2 + min(frac(c), 1/2) at both ends; a midpoint quadrature
    would make the on-fraction a staircase with harmonics far above the line Nyquist limit)."""
    w, h = size
    t0 = rng.uniform(0, 1 / hz)

    def cycles_on(c):
        return np.floor(c) / 2 + np.minimum(c - np.floor(c), 0.5)

    c0 = (t0 + np.arange(h) * row_time_s) * hz
    on = (cycles_on(c0 + exposure_s * hz) - cycles_on(c0)) / (exposure_s * hz)  # (h,) fraction of the exposure
    v, u = np.mgrid[0:h, 0:w]
    disc = np.clip(radius + 0.5 - np.hypot(u - centre[0], v - centre[1]), 0, 1)
    img = 10 + 200 * disc * on[:, None] + noise_dn * rng.normal(size=(h, w))
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


@pytest.mark.parametrize("row_time_s,hz", [(41.67e-6, 2000.0), (20e-6, 3000.0), (8e-6, 4000.0)])
def test_row_time_within_half_percent(row_time_s, hz):
    rng = np.random.default_rng(int(hz))
    frames = [render_banded_led(rng, row_time_s, hz, centre=(400 + rng.uniform(-80, 80), 300)) for _ in range(6)]
    r = calibrate_row_time(frames, hz)
    assert abs(r.row_time_s / row_time_s - 1) < 0.005
    assert abs(r.row_time_s - row_time_s) < 4 * r.sigma_row_time_s
    assert r.frames_used == 6 and not r.skipped_frames


def test_frames_without_led_are_skipped_and_named():
    rng = np.random.default_rng(1)
    frames = [
        (0, render_banded_led(rng, 30e-6, 2500.0)),
        (1, np.full((600, 800), 10, np.uint8)),
        (2, ValueError("corrupt")),
        (3, render_banded_led(rng, 30e-6, 2500.0)),
    ]
    r = calibrate_row_time(frames, 2500.0)
    assert r.skipped_frames == [1, 2] and r.frames_used == 2
    with pytest.raises(CalibrationError, match="no frame shows a banded LED"):
        calibrate_row_time([np.full((600, 800), 10, np.uint8)], 2500.0)


def test_combination_is_inverse_variance_with_honest_sigma():
    rng = np.random.default_rng(2)
    z = []
    for _ in range(400):
        s = rng.uniform(0.5, 2.0, 10) * 1e-8
        v = 3e-5 + s * rng.normal(size=10)
        r = combine_row_times(v, s)
        z.append((r.row_time_s - 3e-5) / r.sigma_row_time_s)
    z = np.abs(np.array(z))
    # Birge inflation only widens: coverage at least nominal, not grossly conservative
    assert 0.66 <= np.mean(z <= 1) <= 0.86
    assert np.mean(z <= 3) >= 0.99


def test_combination_rejects_gross_outliers_and_inflates_for_scatter():
    v = np.array([3.0, 3.01, 2.99, 3.0, 6.0, 3.02]) * 1e-5  # frame 4 locked on a harmonic
    s = np.full(6, 1e-8)
    r = combine_row_times(v, s, frames=[10, 11, 12, 13, 14, 15])
    assert r.rejected_frames == [14]
    assert r.row_time_s == pytest.approx(3.004e-5, rel=1e-3)
    assert r.birge_ratio > 5 and r.sigma_row_time_s > 5e-9 * 5


def test_led_frequency_tolerance_adds_in_quadrature():
    rng = np.random.default_rng(3)
    frames = [render_banded_led(rng, 30e-6, 2500.0) for _ in range(3)]
    a = calibrate_row_time(frames, 2500.0)
    b = calibrate_row_time(frames, 2500.0, known_hz_rel_sigma=1e-3)
    assert b.row_time_s == a.row_time_s
    assert b.sigma_row_time_s == pytest.approx(np.hypot(a.sigma_row_time_s, 1e-3 * a.row_time_s))

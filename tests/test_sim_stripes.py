"""Rolling-shutter stripes measured on rendered frames: band width = 1 / (2 f t_r) (paper eq. 20),
the paper's Table 3 widths (3 px at 4 kHz, 6 px at 2 kHz), and symbol boundaries inside LED images."""

import numpy as np
import pytest

from occjax.protocol import LineCode
from occjax.sim import FSOOK, LED, CameraModel, Clock, Pose, Scene, SensorModel, Simulation, Tone, render_frame
from occjax.sim.render import led_truth


def band_widths_crossings(profile):
    """Widths (samples) between successive mid-level crossings of a stripe profile."""
    p = np.asarray(profile, float)
    level = 0.5 * (np.percentile(p, 95) + np.percentile(p, 5))
    s = p - level
    i = np.nonzero(np.sign(s[:-1]) * np.sign(s[1:]) < 0)[0]
    x = i + s[i] / (s[i] - s[i + 1])  # linear interpolation of each crossing
    return np.diff(x)


def period_fft(profile, oversample=64):
    """Dominant period (samples) of a profile by zero-padded FFT with a Hann window."""
    p = np.asarray(profile, float)
    p = (p - p.mean()) * np.hanning(len(p))
    n = oversample * len(p)
    spec = np.abs(np.fft.rfft(p, n))
    spec[:oversample] = 0  # ignore the DC neighbourhood
    k = int(np.argmax(spec))
    a, b, c = np.log(spec[k - 1 : k + 2] + 1e-300)
    k = k + 0.5 * (a - c) / (a - 2 * b + c)
    return n / k


def led_profile(img, axis_rows=True, core=0.7, cols_frac=0.25):
    """Line profile through a single bright blob: mean of its central columns (rows) over the
    central ``core`` of its extent along the readout axis."""
    im = img.astype(float) if axis_rows else img.T.astype(float)
    mask = im > im.min() + 0.3 * (im.max() - im.min())
    rows = np.nonzero(mask.any(1))[0]
    cols = np.nonzero(mask.any(0))[0]
    r0, r1 = rows[0], rows[-1]
    c0, c1 = cols[0], cols[-1]
    rc, cc = 0.5 * (r0 + r1), 0.5 * (c0 + c1)
    hr, hc = 0.5 * core * (r1 - r0), cols_frac * (c1 - c0)
    return im[int(rc - hr) : int(rc + hr), int(cc - hc) : int(cc + hc) + 1].mean(1)


def tone_scene(f_hz, row_time, axis="rows", exposure=1 / 8000, width=800, height=600):
    cam = CameraModel(width, height, 650.0, 650.0, (width - 1) / 2, (height - 1) / 2, row_time, exposure, 10.0,
                      readout_axis=axis)  # fmt: skip
    led = LED(0, 1, "tone", (0.0, 0.0, 1.0), 0.6, Tone(f_hz, Clock(0.0, 0.0), 0.3), 1.2e6)
    return Scene([led], 1e5), cam


@pytest.mark.parametrize(
    "f_hz, row_time, axis",
    [(2000.0, 1 / 24000, "rows"), (4000.0, 1 / 24000, "rows"), (3000.0, 1 / 24000, "rows"), (2000.0, 20e-6, "rows"),
     (4000.0, 20e-6, "rows"), (1000.0, 10e-6, "rows"), (2500.0, 30e-6, "cols"), (4000.0, 1 / 24000, "cols")],
)  # fmt: skip
def test_band_width_matches_eq20(f_hz, row_time, axis):
    scene, cam = tone_scene(f_hz, row_time, axis, exposure=min(1 / 8000, 0.45 / f_hz))
    img, _ = render_frame(scene, cam, Pose((0.0, 0.0, 0.0)), 0.0123, np.random.default_rng(0), SensorModel())
    prof = led_profile(img, axis_rows=(axis == "rows"))
    expected = 1.0 / (2.0 * f_hz * row_time)
    widths = band_widths_crossings(prof)
    assert len(widths) >= 3
    assert abs(np.mean(widths) - expected) < 0.03 * expected, (np.mean(widths), expected)
    assert abs(0.5 * period_fft(prof) - expected) < 0.02 * expected


def test_paper_table3_stripes_are_3_and_6_px():
    """Measured on the paper-table3 scenario itself: 4 kHz LEDs show 3 px bands, 2 kHz ones 6 px."""
    sim = Simulation("paper-table3", n_frames=12, seed=5)
    seen = set()
    for i in range(sim.n_frames):
        img, truth = sim.frame(i)
        for t in truth:
            if t["kind"] != "occ" or not t["visible"] or t["boundary_in_image"]:
                continue
            u, v, a = t["ellipse_u_px"], t["ellipse_v_px"], t["semi_minor_px"]
            rows = slice(int(v - 0.7 * a), int(v + 0.7 * a))
            prof = img[rows, int(u - 0.3 * a) : int(u + 0.3 * a)].astype(float).mean(1)
            w = np.median(band_widths_crossings(prof))
            expected = {2000: 6.0, 4000: 3.0}[int(round(t["freq_hz"] / 1000)) * 1000]
            assert abs(w - expected) < 0.35, (i, t["led_id"], w, expected)
            seen.add(expected)
    assert seen == {3.0, 6.0}


def fsook_setup(offset, t0=-0.011, size=0.5, dist=1.0):
    code = LineCode()
    cam = CameraModel(800, 600, 650.0, 650.0, 399.5, 299.5, 1 / 24000, 1 / 8000, 20.0)
    led = LED(0, 9, "occ", (0.0, 0.0, dist), size, FSOOK(9, code, Clock(offset, t0), 0, 0.0), 1.2e6)
    return Scene([led], 1e5), cam, led


def test_boundary_rate_matches_clock_drift():
    """With a +1% clock, symbol boundaries slide through the frames: the share of frames with a
    boundary inside the LED image is (LED readout span + exposure) / symbol period."""
    offset = 0.01
    scene, cam, led = fsook_setup(offset, size=0.17, dist=2.0)
    pose = Pose((0.0, 0.0, 0.0))
    n = 600  # six drift cycles (1 / offset frames each)
    rows = [led_truth(led, cam, pose, i / cam.fps, i) for i in range(n)]
    span = rows[0]["line_last"] - rows[0]["line_first"]
    window = span * cam.row_time_s + cam.exposure_s
    expected = n * window * 20.0 * (1 + offset)
    got = sum(r["boundary_in_image"] for r in rows)
    assert abs(got - expected) <= 6 + 1, (got, expected)
    # no drift: the boundary stays put, so it is in every frame or in none
    scene0, cam0, led0 = fsook_setup(0.0, t0=-0.011)
    flags = {led_truth(led0, cam0, pose, i / 20.0, i)["boundary_in_image"] for i in range(50)}
    assert len(flags) == 1


def test_stripe_frequency_changes_at_the_truth_boundary_row():
    """Where truth says a boundary falls inside a big LED and the two symbols differ, the rendered
    bands above and below the boundary row have the widths of the two subcarriers."""
    scene, cam, led = fsook_setup(0.01, size=0.5, dist=1.0)
    pose = Pose((0.0, 0.0, 0.0))
    checked = 0
    for i in range(200):
        t = led_truth(led, cam, pose, i / cam.fps, i)
        if not t["boundary_in_image"] or t["symbol_first"] == t["symbol_last"]:
            continue
        b = t["boundary_line"]
        lo, hi = t["line_first"] + 40, t["line_last"] - 40
        if not (lo + 40 < b < hi - 40):
            continue
        img, _ = render_frame(scene, cam, pose, i / cam.fps, np.random.default_rng(i), SensorModel())
        u = int(round(t["u_px"]))
        above = img[lo : int(b) - 6, u - 40 : u + 40].astype(float).mean(1)
        below = img[int(b + cam.exposure_s / cam.row_time_s) + 6 : hi, u - 40 : u + 40].astype(float).mean(1)
        w_above, w_below = np.median(band_widths_crossings(above)), np.median(band_widths_crossings(below))
        want = {0: 6.0, 1: 3.0}
        assert abs(w_above - want[t["symbol_first"]]) < 0.4, (i, w_above, t)
        assert abs(w_below - want[t["symbol_last"]]) < 0.4, (i, w_below, t)
        checked += 1
        if checked == 3:
            break
    assert checked >= 2


@pytest.mark.parametrize("axis", ["rows", "cols"])
def test_each_line_integrates_its_own_exposure_window(axis):
    """Rendered / always-on rendered = on-time fraction of line n's window [t + n t_r, + T_exp],
    point-sampled here from the tone's definition (phase0 + f (t - t0)(1 + eps), on for frac < 1/2)."""
    from occjax.sim import Constant, render_electrons

    f, eps, t0, ph0, t_frame = 2700.0, 0.004, 0.0021, 0.31, 0.05
    cam = CameraModel(640, 480, 600.0, 600.0, 319.5, 239.5, 33e-6, 2.2e-4, 20.0, readout_axis=axis)
    pose = Pose((0.0, 0.0, 0.0), 0.05, -0.04, 0.3)
    tone = LED(0, 1, "tone", (0.05, 0.02, 1.2), 0.4, Tone(f, Clock(eps, t0), ph0), 1e7)
    const = LED(0, -1, "illumination", (0.05, 0.02, 1.2), 0.4, Constant(), 1e7)
    e_tone, _ = render_electrons(Scene([tone], 0.0), cam, pose, t_frame)
    e_const, _ = render_electrons(Scene([const], 0.0), cam, pose, t_frame)
    core = e_const > 0.999 * e_const.max() * 0.9  # well inside the disc
    ratio = np.where(core, e_tone / np.where(core, e_const, 1.0), np.nan)
    lines = np.nonzero(core.any(1 if axis == "rows" else 0))[0]
    s = (np.arange(4000) + 0.5) / 4000 * cam.exposure_s
    for n in lines[::7]:
        t = t_frame + n * cam.row_time_s + s
        phi = ph0 + f * (t - t0) * (1 + eps)
        want = np.mean((phi % 1.0) < 0.5)
        got = np.nanmean(ratio[n] if axis == "rows" else ratio[:, n])
        assert abs(got - want) < 2e-3, (n, got, want)

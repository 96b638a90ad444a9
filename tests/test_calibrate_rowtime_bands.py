"""Row time from any banded capture: whole-sensor flicker frames (occjax.sim.flicker, exact exposure
integrals), several tones at once (tests/_stripes.py, an independent renderer), the checks that
catch a wrong --known-hz or a misassigned tone, and the statistics they rest on."""

import numpy as np
import pytest
from _stripes import Led, render

from occjax.calibrate.errors import CalibrationError
from occjax.calibrate.rowtime import calibrate_row_time, chi2_sf, cluster_bands, leave_one_out_z, match_tones
from occjax.sim.flicker import FlickerCapture, FlickerTone, on_time
from occjax.sim.sensor import SensorModel

TARGET = 5e-4  # issue 12: 0.05 % from one 1080p frame at 1 kHz


def _one_frame(cap, seed=0):
    rng = np.random.default_rng(seed)
    return cap.render(rng, t_frame=rng.uniform(0, 1))


@pytest.fixture(scope="session")
def flicker_1080p():
    cap = FlickerCapture()  # 1920x1080, 20 us, 1 kHz, 1/8000 s, cos^4 vignetting, tilt, noise
    return cap, _one_frame(cap, 1)


def test_flicker_exposure_integral_is_exact():
    """on_time against a dense numerical integral of the square wave (duty 0.3, clock offset)."""
    tone = FlickerTone(1000.0, duty=0.3, phase_cycles=0.17, clock_offset=2e-4)
    t0 = np.array([0.0, 1.2345e-4, 7.77e-3])
    te = 3.3e-4
    s = t0[:, None] + (np.arange(200000) + 0.5) / 200000 * te
    phi = tone.phase_cycles + tone.camera_hz * s
    num = ((phi - np.floor(phi)) < 0.3).mean(axis=1) * te
    np.testing.assert_allclose(on_time(tone, t0, te), num, atol=2e-9)


def test_whole_sensor_flicker_frame_1080p(flicker_1080p):
    """The standard read-out-time frame (whole sensor through a diffuser, 1 kHz): one frame."""
    cap, img = flicker_1080p
    r = calibrate_row_time([img], 1000.0)
    err = r.row_time_s / cap.row_time_s - 1
    assert abs(err) < TARGET
    assert abs(r.row_time_s - cap.row_time_s) < 4 * r.sigma_row_time_s
    assert r.status == "ok" and not r.warnings
    assert r.per_tone[0]["kinds"] == ["flicker"] and r.frames_used == 1
    (b,) = r.bands
    assert b["lines"] == (0, 1079) and b["across"][1] - b["across"][0] > 1800  # the full frame, all columns


@pytest.mark.parametrize(
    "kw,hz",
    [
        # settings not designed on: other resolution, read-out axis, JPEG, tone curve, exposure, duty
        (dict(width=1280, height=720, readout_axis="cols", row_time_s=12e-6, exposure_s=1 / 4000), 1000.0),
        (
            dict(
                width=640,
                height=480,
                row_time_s=38e-6,
                exposure_s=1 / 3000,
                tones=(FlickerTone(2000.0, duty=0.3),),
                vignetting_f_px=450.0,
                flux_e_per_s=1e7,
                sensor=SensorModel(gain_dn_per_e=0.04, jpeg_quality=70, gamma=2.2),
            ),
            2000.0,
        ),
        (dict(width=1440, height=1080, row_time_s=31e-6, exposure_s=1 / 1200, flux_e_per_s=1e7), 1000.0),
    ],
)
def test_flicker_frames_on_other_settings(kw, hz):
    cap = FlickerCapture(**{**kw, "tones": kw.get("tones", (FlickerTone(hz),))})
    r = calibrate_row_time([_one_frame(cap, 7)], hz, readout_axis=cap.readout_axis)
    assert abs(r.row_time_s / cap.row_time_s - 1) < TARGET
    assert abs(r.row_time_s - cap.row_time_s) < 4 * r.sigma_row_time_s
    assert r.status == "ok"


def test_video_frames_are_combined():
    """A video (gyroflow averages its frames): 5 frames, LED phase drifting between them."""
    cap = FlickerCapture(width=960, height=540, row_time_s=33e-6, exposure_s=1 / 5000)
    frames = cap.frames(5, seed=3, fps=29.97)
    one = calibrate_row_time(frames[:1], 1000.0)
    r = calibrate_row_time(frames, 1000.0)
    assert r.frames_used == 5 and abs(r.row_time_s / cap.row_time_s - 1) < TARGET
    assert r.sigma_row_time_s < one.sigma_row_time_s
    assert len(r.per_frame) == 5 and all(p["used"] for p in r.per_frame)


def test_sigma_is_honest_when_noise_dominates():
    """Dim 640x480 frames (a few DN): the band-frequency sigma covers the error."""
    cap = FlickerCapture(width=640, height=480, row_time_s=30e-6, flux_e_per_s=1e5, exposure_s=1 / 4000)
    z = []
    for seed in range(10):
        r = calibrate_row_time([_one_frame(cap, seed)], 1000.0)
        z.append((r.row_time_s - cap.row_time_s) / r.sigma_row_time_s)
    z = np.abs(z)
    assert np.all(z < 4) and 0.4 < np.sqrt(np.mean(z**2)) < 1.6


def test_two_leds_lighting_two_zones():
    """Two LEDs behind one diffuser, each lighting half the frame: one estimate per tone."""
    cap = FlickerCapture(width=1280, height=720, tones=(FlickerTone(1000.0), FlickerTone(1370.0)), zones=True)
    img = _one_frame(cap, 2)
    r = calibrate_row_time([img], tones_hz=[1000.0, 1370.0], recorded_row_time_s=cap.row_time_s)
    assert [p["tone_hz"] for p in r.per_tone] == [1000.0, 1370.0]
    for p in r.per_tone:
        assert abs(p["row_time_s"] / cap.row_time_s - 1) < TARGET
    assert abs(r.row_time_s / cap.row_time_s - 1) < TARGET and r.status == "ok"
    # one known frequency for two LEDs: which is which cannot be told without more information
    with pytest.raises(CalibrationError, match="ambiguous"):
        calibrate_row_time([img], 1000.0)
    # ... the recording's row time decides, and says so
    r = calibrate_row_time([img], 1000.0, recorded_row_time_s=cap.row_time_s)
    assert abs(r.row_time_s / cap.row_time_s - 1) < TARGET
    assert r.status == "inconsistent" and any("no given tone explains" in w for w in r.warnings)


def test_wrong_known_hz_warns_against_the_recordings_row_time(flicker_1080p):
    cap, img = flicker_1080p
    r = calibrate_row_time([img], 1220.0, recorded_row_time_s=cap.row_time_s)
    assert r.status == "inconsistent"
    (w,) = [w for w in r.warnings if "disagrees with the recording" in w]
    assert "-18" in w and "blinks at 1000 Hz" in w  # 1000/1220 - 1 = -18 %; the implied LED frequency


# ------------------------------------------------------------------------------- several tones


TONE_HZ = (2000.0, 2500.0, 3000.0, 3500.0)
MAP_HZ = (2000.0, 2500.0, 3000.0, 3500.0, 4000.0)  # the map has a tone that is not in view
ROW_S = 30e-6


@pytest.fixture(scope="session")
def tone_frames():
    """4 tone LEDs (independent renderer: exact square wave sampled 48x per exposure, blur, JPEG)."""
    rng = np.random.default_rng(11)
    centres = [(200, 170), (600, 170), (200, 430), (600, 430)]

    def frames(actual_hz):
        out = []
        for k in range(4):
            leds = [
                Led((cx + rng.uniform(-20, 20), cy + rng.uniform(-20, 20)), 75, freq_hz=f, phase=rng.uniform())
                for (cx, cy), f in zip(centres, actual_hz, strict=True)
            ]
            out.append(render(leds=leds, row_time_s=ROW_S, exposure_s=1e-4, t0=0.05 * k, seed=k, jpeg_quality=90))
        return out

    return frames(TONE_HZ), frames((2000.0, 2515.0, 3000.0, 3500.0))  # the second: one LED 0.6 % off


def test_several_tones_matched_by_ratio_and_combined(tone_frames):
    good, _ = tone_frames
    r = calibrate_row_time(good, tones_hz=MAP_HZ, recorded_row_time_s=ROW_S)
    assert [p["tone_hz"] for p in r.per_tone] == list(TONE_HZ)
    assert all(p["bands"] == 4 for p in r.per_tone)
    assert abs(r.row_time_s / ROW_S - 1) < TARGET
    assert r.status == "ok", r.warnings
    assert r.tones_p_value > 1e-3


def test_misassigned_tone_is_named(tone_frames):
    _, off = tone_frames
    r = calibrate_row_time(off, tones_hz=MAP_HZ)
    assert r.status == "inconsistent"
    (w,) = [w for w in r.warnings if "disagree" in w]
    assert "2500 Hz gives" in w
    # with the LED clocks' tolerance given (1 %), the same data are consistent
    r = calibrate_row_time(off, tones_hz=MAP_HZ, known_hz_rel_sigma=0.01)
    assert r.status == "ok" and abs(r.row_time_s / ROW_S - 1) < 0.01


def test_one_known_hz_with_several_tones_in_view_is_refused(tone_frames):
    good, _ = tone_frames
    with pytest.raises(CalibrationError, match="ambiguous"):
        calibrate_row_time(good, 2000.0)


def test_no_bands_explained(flicker_1080p):
    cap, img = flicker_1080p
    with pytest.raises(CalibrationError, match="--known-hz is probably wrong") as exc:
        calibrate_row_time([img], 20.0)  # bands would be at 20 Hz * t: outside the range searched
    assert "0.02 cycles/line" in str(exc.value)
    dead = FlickerCapture(width=640, height=480, exposure_s=1 / 1000)  # exposure = one LED period
    with pytest.raises(CalibrationError, match="multiple of the LED period"):
        calibrate_row_time([_one_frame(dead)], 1000.0, exposure_s=1 / 1000)
    with pytest.raises(CalibrationError, match="other image axis"):
        calibrate_row_time([img], 1000.0, readout_axis="cols")


# ---------------------------------------------------------------------------------- statistics


def test_chi2_survival_and_leave_one_out():
    from scipy import stats

    for x, k in [(0.5, 1), (7.8, 3), (40.0, 12), (3.0, 7)]:
        assert chi2_sf(x, k) == pytest.approx(stats.chi2.sf(x, k), rel=1e-9)
    v, s = np.array([1.0, 1.1, 0.95, 2.0]), np.array([0.1, 0.2, 0.1, 0.3])
    z = leave_one_out_z(v, s)
    for i in range(4):
        o = np.delete(np.arange(4), i)
        w = 1 / s[o] ** 2
        m, sm = (w * v[o]).sum() / w.sum(), 1 / np.sqrt(w.sum())
        assert z[i] == pytest.approx((v[i] - m) / np.hypot(s[i], sm))


def test_clusters_and_scale_free_tone_matching():
    # bands of 2500 and 3500 Hz at t = 24 us (and a reflection of the 2500 one), map 2000..4000
    t = 24e-6
    nu = np.array([2500 * t, 2500 * t * 1.0002, 3500 * t, 2500 * t * 0.9999])
    lab = cluster_bands(nu, np.full(4, 1e-6))
    assert lab[0] == lab[1] == lab[3] != lab[2]
    c_nu = np.array([np.median(nu[lab == c]) for c in range(2)])
    m = match_tones(c_nu, np.bincount(lab), MAP_HZ, (2e-6, 2e-4))
    best = m[0]
    assert best.row_time_s == pytest.approx(t, rel=1e-3) and best.explained_bands == 4
    # ratio 1.4 is only 2500:3500 in this map; 2000:2800 etc. would need tones the map lacks
    assert all(x.explained_bands < 4 for x in m[1:])

"""Whole-extent measurement (occjax.decode.halo) on renders with veiling glare (tests/_stripes.py
with a long-tailed PSF applied to the disc before the line's modulation)."""

import numpy as np
import pytest
from _stripes import Led, render, row_on_fraction

from occjax.decode import decode_frame, decode_recording
from occjax.decode.frame import FrameParams, analyse
from occjax.decode.regions import prepare
from occjax.io import read_recording, write_recording

TR = 21.035e-6  # Lumia 1020 line time
TONES = [2000.0, 2500.0, 3000.0, 3500.0, 4000.0]  # a 5-tone rig
XY = [(200.0, 160.0), (520.0, 170.0), (840.0, 150.0), (330.0, 440.0), (700.0, 450.0)]
GLARE = (0.3, 6.0, 150.0)


def _frame(seed, radius=14.0, glare=GLARE, **kw):
    rng = np.random.default_rng(seed)
    leds = [
        Led(c, radius, brightness=1.5, freq_hz=f * (1 + rng.normal(0, 0.004)), phase=rng.uniform())
        for c, f in zip(XY, TONES, strict=True)
    ]
    args = dict(row_time_s=TR, exposure_s=1e-4, glare=glare, background=0.01, jpeg_quality=90, gamma=2.2, seed=seed)
    args.update(kw)
    return leds, render((600, 1040), leds, **args)


def _by_truth(out, leds):
    got = []
    for led in leds:
        d = [np.hypot(o["center_px"][0] - led.center[0], o["center_px"][1] - led.center[1]) for o in out]
        got.append(out[int(np.argmin(d))] if d and min(d) < 2.0 else None)
    return got


@pytest.fixture(scope="module")
def glare_frames():
    return [_frame(seed) for seed in range(3)]


def test_halo_frequencies_beat_the_core(glare_frames):
    """28-line cores (1.2 periods of 2 kHz): over the halo the frequency error drops by > 2x,
    to ~1 %, and the band lines are > 2x the core's."""
    err = {True: [], False: []}
    for leds, img in glare_frames:
        for whole in (True, False):
            out = decode_frame(img, TR, TONES, scheme="tone", min_led_px=10, whole_extent=whole)
            for led, o in zip(leds, _by_truth(out, leds), strict=True):
                assert o is not None
                err[whole].append(o["freq_hz"] / led.freq_hz - 1)
                if whole:
                    assert o["band_lines"][2] > 2 * o["core_lines"][2]
                    assert o["band_lines"][0] < o["core_lines"][0] and o["band_lines"][1] > o["core_lines"][1]
    rms = {k: float(np.sqrt(np.mean(np.square(v)))) for k, v in err.items()}
    assert rms[True] < 0.015 and rms[True] < 0.5 * rms[False], rms


def test_halo_ids_in_a_recording(tmp_path, glare_frames):
    meta = {
        "camera": {"width": 1040, "height": 600, "row_time_s": TR, "exposure_s": 1e-4},
        "fps": 20.0,
        "modulation": {"scheme": "tone"},
        "leds": [{"id": k, "position_m": [0.5 * k, 0.0, 2.0], "tone_hz": f} for k, f in enumerate(TONES)],
    }
    frames = [img for _, img in glare_frames]
    rec = read_recording(write_recording(tmp_path / "rec", meta, frames))
    res = decode_recording(rec, min_led_px=10)
    for (leds, _), fr in zip(glare_frames, res.frames, strict=True):
        assert [o["id"] for o in _by_truth(fr["leds"], leds)] == list(range(5))


def test_no_halo_no_change():
    """Without glare the light ends at the disc's blur: the measurement is the core's, exactly."""
    leds, img = _frame(7, radius=25.0, glare=None, jpeg_quality=None, gamma=None)
    a = decode_frame(img, TR, TONES, scheme="tone", whole_extent=True)
    b = decode_frame(img, TR, TONES, scheme="tone", whole_extent=False)
    assert len(a) == 5 and a == b
    assert all(o["band_lines"] == o["core_lines"] for o in a)


def test_halo_profile_is_the_line_modulation():
    """Noise-free 16-bit render: the whole-extent profile is the exposure-integrated modulation of
    each line (up to scale), over > 10x the core's lines."""
    led = Led((500.0, 300.0), 12.0, brightness=0.8, freq_hz=2500.0, phase=0.3)
    img = render((600, 1000), [led], row_time_s=TR, exposure_s=1e-4, glare=GLARE, background=0.01,
                 read_noise=0.0, full_well=1e8, bits=16)  # fmt: skip
    gray, scale = prepare(img)
    p = FrameParams(row_time_s=TR, freqs_hz=tuple(TONES), scheme="tone", min_led_px=10)
    import occjax.decode.halo as halo

    seen = {}
    orig = halo.halo_profile

    def spy(*a, **k):
        seen["hp"] = orig(*a, **k)
        return seen["hp"]

    halo.halo_profile = spy
    try:
        (rec,), _ = analyse(gray, p, scale)
    finally:
        halo.halo_profile = orig
    hp = seen["hp"]
    rows = hp["rows"].astype(int)
    truth = row_on_fraction(led, 600, 0.0, TR, 1e-4)[rows]
    assert rec["band_lines"][2] > 10 * rec["core_lines"][2]
    w = hp["weight"] / hp["weight"].sum()  # (the outermost lines hold a fraction of a code value)
    y, t = hp["profile"] - w @ hp["profile"], truth - w @ truth
    assert (w * y * t).sum() / np.sqrt((w * y * y).sum() * (w * t * t).sum()) > 0.97
    assert abs(rec["freq_hz"] / 2500.0 - 1) < 0.003


@pytest.mark.parametrize("share,sep", [(0.3, 60.0), (0.5, 40.0)])
def test_touching_halos_stay_apart(share, sep):
    """Two beacons close together: at 50 % glare their halos join them into one detected region,
    which the cores split (before: one region at the midpoint, 2677 Hz)."""
    leds = [
        Led((500.0 - sep / 2, 300.0), 13.0, brightness=1.5, freq_hz=2000.0),
        Led((500.0 + sep / 2, 300.0), 13.0, brightness=1.5, freq_hz=3500.0, phase=0.4),
    ]
    img = render((600, 1000), leds, row_time_s=TR, exposure_s=1e-4, glare=(share, 6.0, 150.0), background=0.01,
                 jpeg_quality=90, gamma=2.2, seed=3)  # fmt: skip
    out = decode_frame(img, TR, TONES, scheme="tone", min_led_px=10)
    got = _by_truth(out, leds)
    assert all(o is not None for o in got) and len(out) == 2
    for led, o in zip(leds, got, strict=True):
        assert np.hypot(o["center_px"][0] - led.center[0], o["center_px"][1] - led.center[1]) < 1.0
        assert abs(o["freq_hz"] / led.freq_hz - 1) < 0.02


def test_phone_photo_tone_ids_and_centres(tmp_path):
    """The simulator's phone-photo rig (half size: 1512x2016, glare, domed and hot-spot discs seen
    at 30-50 deg, 4 % reflections, a doorway and wall lights), photos 1-3 (2.5-5 m): every beacon
    right with its centre within 2 px, every reflection reported, no other region with an ID.
    Before: circles 20-45 px off on the elliptic discs, wall lights decoded as LEDs."""
    import csv

    sim = pytest.importorskip("occjax.sim")
    sc = sim.scenarios.phone_photo_tone(0.5)
    s = sim.Simulation(sc, n_frames=4, seed=1)
    rec = read_recording(s.write(tmp_path / "pp"))
    res = decode_recording(rec)
    with open(rec.extra_path("truth_leds.csv")) as f:
        truth = [r for r in csv.DictReader(f) if r["visible"] == "1" and r["cut_by_border"] == "0"]
    for fr in res.frames[1:]:
        here = [r for r in truth if int(r["frame"]) == fr["index"] and r["kind"] in ("tone", "reflection")]
        claimed = []
        for r in here:
            u, v = float(r["u_px"]), float(r["v_px"])
            d = [np.hypot(o["center_px"][0] - u, o["center_px"][1] - v) for o in fr["leds"]]
            o = fr["leds"][int(np.argmin(d))]
            if r["kind"] == "tone":
                assert min(d) < 2.0 and o["id"] == int(r["led_id"]), (fr["index"], r["led_id"], min(d), o["id"])
                claimed.append(id(o))
            elif min(d) < 2.0:
                assert o["id"] is None and o.get("reflection_of") == int(r["led_id"])
        assert all(id(o) in claimed for o in fr["leds"] if o["id"] is not None)

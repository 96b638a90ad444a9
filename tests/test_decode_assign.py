"""One LED, one region: the frame's joint assignment against brute-force enumeration, the radiance
rule for reflections, and reflections in rendered recordings (tones and 2FSOOK)."""

import dataclasses
import itertools

import numpy as np
import pytest
from _stripes import PAPER, Led, fsook_leds, paper_meta, render

from occjax.decode import decode_recording
from occjax.decode.assign import assign, radiance_term
from occjax.io import read_recording, write_recording
from occjax.protocol import LineCode


def _brute(S, ll_none):
    """Every matching of K regions to I IDs or none: (best total, its labels, best total per (k, option))."""
    K, n = S.shape
    best, lab = -np.inf, None
    per = {}
    for choice in itertools.product(range(-1, n), repeat=K):
        used = [c for c in choice if c >= 0]
        if len(used) != len(set(used)):
            continue
        tot = sum(ll_none[k] if c < 0 else S[k, c] for k, c in enumerate(choice))
        if tot > best:
            best, lab = tot, choice
        for k, c in enumerate(choice):
            per[k, c] = max(per.get((k, c), -np.inf), tot)
    return best, np.array(lab), per


@pytest.mark.parametrize("seed", range(6))
def test_assignment_is_the_joint_optimum(seed):
    rng = np.random.default_rng(seed)
    K, n = rng.integers(2, 5), rng.integers(2, 5)
    ll = rng.normal(0, 3, (K, n))
    ll_none = rng.normal(-2, 1, K)
    level = rng.uniform(0.2, 1.0, K)
    a = assign(ll, ll_none, level)
    cand = ll > ll_none[:, None]
    S = np.where(cand, ll + radiance_term(cand, level), -np.inf)
    best, lab, per = _brute(S, ll_none)
    assert np.array_equal(a.label, lab)
    for k in range(K):
        for j, score in a.options[k]:
            assert abs(score - (per[k, j] - best)) < 1e-9
        # confidence: the softmax of the region's max-marginals
        sc = np.array([s for _, s in a.options[k]])
        own = dict(a.options[k])[int(a.label[k])]
        assert abs(a.confidence[k] - np.exp(own) / np.exp(sc).sum()) < 1e-12


def test_nearest_tone_is_not_the_joint_answer():
    # two regions both nearest to tone 0, but the second one fits tone 1 too: jointly 0 -> A, 1 -> B
    ll = np.array([[0.0, -30.0], [-1.0, -3.0]])
    a = assign(ll, np.array([-8.0, -8.0]), [0.5, 0.5])
    assert a.label.tolist() == [0, 1]


def test_reflection_is_the_fainter_copy_whatever_its_frequency_fit():
    # the reflection (region 1) fits the tone better than the LED (region 0) but is fainter
    ll = np.array([[-2.0], [-0.1]])
    a = assign(ll, np.array([-8.0, -8.0]), [0.6, 0.3])
    assert a.label.tolist() == [0, -1] and a.reflection_of.tolist() == [-1, 0]
    assert a.confidence[0] > 0.99
    # equal (saturated) levels: the frequencies decide, and the confidence says it is close
    a = assign(ll, np.array([-8.0, -8.0]), [0.6, 0.6])
    assert a.label.tolist() == [-1, 0] and a.confidence[1] < 0.9


TR = PAPER["row_time_s"]


def test_tone_reflection_in_a_render(tmp_path):
    """4 tone beacons and a fainter, smaller copy of one (a specular reflection: the same square
    wave, 30 % of its radiance); the copy fits its tone as well as the beacon does."""
    tones = [1500.0, 2000.0, 2500.0, 3000.0]
    xy = [(180.0, 150.0), (560.0, 160.0), (200.0, 420.0), (600.0, 430.0)]
    leds = [
        Led(c, 28, brightness=0.8, freq_hz=f, phase=0.1 * k) for k, (c, f) in enumerate(zip(xy, tones, strict=True))
    ]
    refl = dataclasses.replace(leds[2], center=(400.0, 300.0), radius=14, brightness=0.25)
    frames = [render(leds=leds + [refl], row_time_s=TR, t0=0.05 * n, seed=n, jpeg_quality=90) for n in range(3)]
    meta = {
        "camera": {"width": 800, "height": 600, "row_time_s": TR, "exposure_s": PAPER["exposure_s"]},
        "fps": 20.0,
        "modulation": {"scheme": "tone"},
        "leds": [{"id": 10 + k, "position_m": [0.5 * k, 0.0, 2.0], "tone_hz": f} for k, f in enumerate(tones)],
    }
    res = decode_recording(read_recording(write_recording(tmp_path / "rec", meta, frames)))
    for fr in res.frames:
        got = {}
        for d in fr["leds"]:
            k = int(np.argmin([np.hypot(d["center_px"][0] - x, d["center_px"][1] - y) for x, y in xy + [(400, 300)]]))
            got[k] = d
        assert [got[k]["id"] for k in range(4)] == [10, 11, 12, 13]
        assert got[4]["id"] is None and got[4]["reflection_of"] == 12
    assert sorted(t["id"] for t in res.tracks if t["id"] is not None) == [10, 11, 12, 13]
    assert [t["status"] for t in res.tracks if t.get("reflection_of") == 12] == ["reflection"]


def test_fsook_reflection_in_a_recording(tmp_path):
    """A 2FSOOK LED and its reflection decode to the same ID: only the LED keeps it."""
    code = LineCode()
    n = 40
    xy = [(200.0, 150.0), (520.0, 310.0)]
    leds = fsook_leds([5, 12], xy, [26, 22], code=code, n_frames=n, seed=3)
    refl = dataclasses.replace(leds[0], center=(330.0, 460.0), radius=16, brightness=0.3)
    frames = (render(leds=leds + [refl], row_time_s=TR, t0=k / 20.0, seed=k) for k in range(n))
    path = write_recording(tmp_path / "rec", paper_meta([(5, (0, 0, 2)), (12, (0.5, 0, 2))]), frames)
    res = decode_recording(read_recording(path))
    ok = [t for t in res.tracks if t["status"] == "ok"]
    assert sorted(t["id"] for t in ok) == [5, 12]
    (r,) = [t for t in res.tracks if t.get("reflection_of") is not None]
    assert r["status"] == "reflection" and r["reflection_of"] == 5 and r["id"] is None
    for fr in res.frames:
        ids = [d["id"] for d in fr["leds"] if d["id"] is not None]
        assert len(ids) == len(set(ids))
        for d in fr["leds"]:
            if np.hypot(d["center_px"][0] - 330, d["center_px"][1] - 460) < 3:
                assert d["id"] is None

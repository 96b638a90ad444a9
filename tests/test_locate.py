"""decode + solve on the shipped recording, checked against its simulator truth."""

import json
import subprocess
import sys

import numpy as np
import pytest

from occjax.io import read_recording
from occjax.locate import frames_to_arrays, locate_recording


@pytest.fixture(scope="module")
def joint(default_rec):
    return locate_recording(read_recording(default_rec))


def test_joint_locates_every_frame_within_centimetres(joint):
    s = joint.summary()
    assert s["n_ok"] == s["n_frames"] == 36
    assert s["error_m"]["median"] < 0.02 and s["error_m"]["p95"] < 0.04
    assert {t["id"] for t in joint.tracks} == {1, 7, 13, 20}


def test_reported_sigma_is_the_right_size(joint):
    """Errors over the frames vs reported sigma: chi-square per axis of plausible size."""
    rec = joint
    err = np.array([f["error_m"] for f in rec.frames])
    sig = np.array([np.linalg.norm(f["sigma_m"]) for f in rec.frames])
    ratio = np.median(err / sig)
    assert 0.2 < ratio < 3.0, ratio


def test_paper_method(default_rec):
    """The paper's eq. 6-15 as printed are exact only for a level camera: in frames where that
    approximation exceeds the centre noise the model check flags the fix (occjax.model_check)."""
    res = locate_recording(read_recording(default_rec), method="paper")
    s = res.summary()
    assert s["status_counts"].get("inconsistent", 0) + s["n_ok"] == 36 and s["n_ok"] >= 24
    assert s["error_m"]["median"] < 0.05


def test_paper_method_needs_focal(default_rec, tmp_path):
    from conftest import make_variant

    meta = json.loads((default_rec / "meta.json").read_text())
    cam = {k: v for k, v in meta["camera"].items() if k not in ("fx", "fy")}
    rec = read_recording(make_variant(default_rec, tmp_path / "nof", 14, camera=cam))
    with pytest.raises(ValueError, match="known focal length"):
        locate_recording(rec, method="paper")


def test_frames_to_arrays_pads_and_drops_unknown_and_duplicates():
    led_map = {1: np.array([0, 0, 2.0]), 2: np.array([1, 0, 2.0])}
    frames = [
        {
            "index": 0,
            "leds": [{"id": 1, "center_px": [1, 2]}, {"id": 9, "center_px": [5, 5]}, {"id": None, "center_px": [0, 0]}],
        },
        {
            "index": 1,
            "leds": [{"id": 2, "center_px": [3, 4]}, {"id": 2, "center_px": [7, 7]}, {"id": 1, "center_px": [8, 9]}],
        },
    ]
    idx, pts, world, mask, ids = frames_to_arrays(frames, led_map)
    assert pts.shape == (2, 4, 2) and mask.sum() == 2
    assert ids == [[1], [1]]
    np.testing.assert_array_equal(pts[1, 0], [8, 9])


def test_locate_cli_json(default_rec, tmp_path):
    from conftest import make_variant

    rec = make_variant(default_rec, tmp_path / "short", 14)
    out = subprocess.run(
        [sys.executable, "-m", "occjax", "locate", str(rec), "--json"], capture_output=True, text=True, check=True
    )
    doc = json.loads(out.stdout)
    f0 = doc["frames"][0]
    assert set(f0) >= {"index", "status", "position_m", "focal_px", "sigma_m", "leds", "error_m"}
    assert set(doc["summary"]["error_m"]) >= {"median", "mean", "p95"}


def test_paper_method_with_emcee_weights(default_rec, tmp_path):
    from conftest import make_variant

    rec = read_recording(make_variant(default_rec, tmp_path / "w", 14))
    res = locate_recording(rec, method="paper", weights="emcee")
    s = res.summary()
    # as printed, eq. 6-15 exceed the centre noise in some frames: those are flagged (test_paper_method)
    assert s["status_counts"].get("inconsistent", 0) + s["n_ok"] == 14 and s["n_ok"] >= 10
    assert s["error_m"]["median"] < 0.05
    # the posterior spread of the camera centre is reported and of the size of the errors
    ratio = np.median([f["error_m"] / np.linalg.norm(f["sigma_m"]) for f in res.frames if f["status"] == "ok"])
    assert 0.1 < ratio < 5.0
    with pytest.raises(ValueError, match="method='paper'"):
        locate_recording(rec, weights="emcee")


def test_undistort_inverts_opencv_radial_distortion():
    import cv2

    from occjax.locate import Intrinsics, _undistort

    class Rec:
        camera = {"k1": -0.08, "k2": 0.01}

    rng = np.random.default_rng(2)
    world = rng.uniform([-1, -1, 2], [1, 1, 3], (2, 4, 3))
    K = np.array([[900.0, 0, 540.0], [0, 900.0, 960.0], [0, 0, 1]])
    dist, ideal = [], []
    for w in world:
        dist.append(cv2.projectPoints(w, np.zeros(3), np.zeros(3), K, np.array([-0.08, 0.01, 0, 0]))[0][:, 0])
        ideal.append(cv2.projectPoints(w, np.zeros(3), np.zeros(3), K, None)[0][:, 0])
    mask = np.array([[True, True, True, False], [True, True, True, True]])
    msgs = []
    out = _undistort(np.array(dist), mask, Rec(), Intrinsics(900.0, 540.0, 960.0, "test"), msgs)
    np.testing.assert_allclose(out[mask], np.array(ideal)[mask], atol=1e-3)
    assert np.array_equal(out[~mask], np.array(dist)[~mask]) and not msgs
    # with an estimated focal the points cannot be undistorted: left as they are, and said so
    same = _undistort(np.array(dist), mask, Rec(), Intrinsics(None, 540.0, 960.0, "est"), msgs)
    assert np.array_equal(same, np.array(dist)) and "not undistorted" in msgs[0]

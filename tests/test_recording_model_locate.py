"""`occjax locate`'s default for a recording of several frames: the recording-level model, on the
shipped simulated recording (its truth.csv and the simulator's IMU offsets in meta.json are the
reference), against the per-frame path; a shared focal length; a fault it sets aside."""

import copy

import numpy as np
import pytest

from occjax.locate import locate_recording


@pytest.fixture(scope="module")
def joint(rec, decoded):
    return locate_recording(rec, decoded=decoded)


def _errors(res):
    return np.array([f["error_m"] for f in res.frames if f["status"] == "ok"])


def test_the_imu_offsets_are_estimated_and_the_fix_beats_the_per_frame_one(rec, decoded, joint):
    per_frame = locate_recording(rec, decoded=decoded, per_frame=True, pixel_sigma=0.3)
    assert per_frame.recording is None and joint.recording["model"] == "recording"
    assert [f["status"] for f in joint.frames] == ["ok"] * 36
    # the per-frame solve takes the biased IMU as unbiased (0.5 deg): with a 0.3 px centre noise it
    # holds the fix, several mm off; with the decoder's covariances (0.03 px) vision holds it
    assert np.median(_errors(joint)) < 0.5 * np.median(_errors(per_frame))
    decoder_cov = locate_recording(rec, decoded=decoded, per_frame=True)
    assert np.median(_errors(joint)) < 1.25 * np.median(_errors(decoder_cov))
    truth = rec.meta["simulation"]["imu_bias_rad"]
    b, s = (np.array(joint.recording[k][:2], float) for k in ("imu_bias_deg", "imu_bias_sigma_deg"))
    z = (b - np.rad2deg([truth["roll"], truth["pitch"]])) / s
    assert np.all(np.abs(z) < 2.0), z  # within 2 sigma of the simulator's offsets
    assert any(w.startswith("IMU estimated with the recording") for w in joint.warnings)


def test_a_shared_focal_length_is_estimated_from_a_sensible_start(rec, decoded):
    """Near-level frames leave focal length and depth free per frame; the shared focal starts at
    the nominal camera.fx (not at the median of degenerate per-frame estimates) and comes out
    consistent with it, with a sigma that carries the depth's uncertainty."""
    res = locate_recording(rec, decoded=decoded, estimate_focal=True)
    r = res.recording
    ok = [f for f in res.frames if f["status"] == "ok"]
    assert len(ok) >= 34
    assert abs(r["focal_px"] - rec.camera["fx"]) < 3 * r["sigma_focal_px"]
    z = [f["error_m"] / np.linalg.norm(f["sigma_m"]) for f in ok]
    assert np.median(z) < 2.0 and max(z) < 5.0


def test_a_fault_every_frame_shares_sets_the_recording_model_aside(rec, decoded):
    """An LED 0.3 m from its map position: the recording model would bend the IMU offsets (tens of
    degrees) and the noise level (hundreds of times the decoder's) around it; it is set aside, and
    the per-frame model check finds and drops the LED."""
    r = copy.deepcopy(rec)
    r.leds[2]["position_m"] = np.asarray(r.leds[2]["position_m"], float) + [0.3, 0.0, 0.0]
    res = locate_recording(r, decoded=decoded)
    assert "scatter" in res.recording["set_aside"]
    assert any("recording model is set aside" in w for w in res.warnings)
    assert not any(w.startswith("IMU estimated with the recording") for w in res.warnings)
    for f in res.frames:
        assert f["status"] == "ok" and [x["id"] for x in f["rejected_leds"]] == [r.leds[2]["id"]]
        assert f["error_m"] < max(5 * np.linalg.norm(f["sigma_m"]), 0.02)  # the "ok" criterion

"""What a located frame carries (occjax locate --json, LocateResult.frames): position and its
sigma, the attitude, OpenCV rvec/tvec, the solver's covariance and the frame time, checked
against the simulator's truth and OpenCV's projection on a tilted capture (the calibration
scenario: roll -17 deg, pitch 15 deg, yaw -173 deg), so that a wrong sign or convention shows."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from occjax.decode import decode_recording
from occjax.io import read_recording
from occjax.locate import COV_PARAMS, locate_recording
from occjax.sim.scenarios import get_scenario
from occjax.sim.simulation import Simulation


@pytest.fixture(scope="module")
def tilted(tmp_path_factory):
    p = tmp_path_factory.mktemp("tilted") / "rec"
    Simulation(get_scenario("calibration"), 14, 1, jpeg_in_render=False).write(p)  # one held pose, 4 LEDs decoded
    rec = read_recording(p)
    return rec, locate_recording(rec), decode_recording(rec)


def test_attitude_rvec_tvec_covariance_and_time_of_a_located_frame(tilted):
    """The default: the recording model (its rms_px is its own model's: the disc outline centres
    at their read-out times, below the pinhole reprojection's)."""
    rec, res, dec = tilted
    assert res.recording is not None and not res.recording.get("set_aside")
    _check_frames(rec, res, dec, exact_rms=False)


def test_the_same_outputs_per_frame(tilted):
    """Per frame (as a single photo): rms_px is the model's own too (the decoded centres corrected
    from the disc outline's centre to the LED centre's image, occjax.per_frame_motion), below the
    pinhole reprojection of the decoded centres."""
    rec, _, dec = tilted
    _check_frames(rec, locate_recording(rec, decoded=dec, per_frame=True), dec, exact_rms=False)


def _check_frames(rec, res, dec, exact_rms):
    truth = {int(r["frame"]): r for r in rec.truth}
    ok = [f for f in res.frames if f["status"] == "ok"]
    assert len(ok) >= 10  # of 14 (the model check flags the worst)
    K = np.array([[rec.camera["fx"], 0, rec.camera["cx"]], [0, rec.camera["fy"], rec.camera["cy"]], [0, 0, 1.0]])
    centres = {fr["index"]: {d["id"]: d["center_px"] for d in fr["leds"] if d["id"] is not None} for fr in dec.frames}
    led = rec.led_positions()
    for f in ok:
        t = truth[f["index"]]
        att = np.asarray(f["attitude_rad"])
        tru = np.array([t["roll_rad"], t["pitch_rad"], t["yaw_rad"]])
        assert np.all(np.abs(tru[:2]) > np.radians(10))  # tilted: a sign error would be > 20 deg off
        d = np.angle(np.exp(1j * (att - tru)))
        assert np.all(np.abs(d) < np.radians(3)), np.degrees(d)
        R, _ = cv2.Rodrigues(np.asarray(f["rvec"]))
        np.testing.assert_allclose(-R.T @ np.asarray(f["tvec"]), f["position_m"], atol=1e-9)  # C = -R^T t
        ids = [i for i in f["leds"] if i not in {r["id"] for r in f["rejected_leds"]}]  # rms over the kept LEDs
        uv, _ = cv2.projectPoints(
            np.array([led[i] for i in ids]), np.asarray(f["rvec"]), np.asarray(f["tvec"]), K, None
        )
        resid = uv[:, 0] - np.array([centres[f["index"]][i] for i in ids])
        pinhole_rms = np.sqrt(np.mean(np.sum(resid**2, 1)))
        if exact_rms:
            assert pinhole_rms == pytest.approx(f["rms_px"], rel=1e-6, abs=1e-9)
        else:
            assert f["rms_px"] <= pinhole_rms
        c = np.asarray(f["cov"]["matrix"])
        assert f["cov"]["params"] == list(COV_PARAMS[: c.shape[0]]) and np.allclose(c, c.T)
        assert np.all(np.linalg.eigvalsh(c) > -1e-12 * np.abs(c).max())
        np.testing.assert_allclose(np.sqrt(np.diag(f["cov_position_m2"])), f["sigma_m"], rtol=1e-12)
        assert f["t_s"] == pytest.approx(f["index"] / rec.fps)
        assert f["dof"] > 0 and 0 <= f["p_value"] <= 1  # the model check's fields sit next to them
    errs = np.array([f["error_m"] for f in ok])
    sig = np.array([np.linalg.norm(f["sigma_m"]) for f in ok])
    assert np.median(errs / sig) < 5  # the reported sigma is of the size of the errors


def test_every_frame_record_has_the_same_fields(tilted):
    _, res, _ = tilted
    keys = {frozenset(f) for f in res.frames}
    assert len(keys) == 1
    assert {"t_s", "attitude_rad", "rvec", "tvec", "cov", "cov_position_m2", "p_value", "status_reason"} <= set(
        next(iter(keys))
    )


def test_fixed_and_free_focal_solves_share_one_covariance_shape_with_their_own_names(tilted):
    """The model check swaps a hypothesis solved with the focal length free into a frame solved
    with it fixed: the covariances must have one shape, and the names follow the solve."""
    import dataclasses

    from occjax.locate import _estimated_cov, frames_to_arrays, resolve_intrinsics, solve_frames

    rec, _, dec = tilted
    _, pts, world, mask, _ = frames_to_arrays(dec.frames[:3], rec.led_positions())
    rp, sg = np.zeros((len(pts), 2)), np.full(len(pts), np.inf)
    fixed = resolve_intrinsics(rec, focal_px=float(rec.camera["fx"]))
    free = dataclasses.replace(fixed, focal_px=None)
    a, b = (solve_frames(pts, world, mask, i, rp, sg) for i in (fixed, free))
    assert a["cov"].shape == b["cov"].shape == (len(pts), len(COV_PARAMS), len(COV_PARAMS))
    ca, cb = _estimated_cov(a["cov"][0]), _estimated_cov(b["cov"][0])
    assert ca["params"] == list(COV_PARAMS[:6]) and cb["params"] == list(COV_PARAMS[:7])
    assert np.sqrt(cb["matrix"][6, 6]) == pytest.approx(b["sigma_focal"][0], rel=1e-9)  # the focal's own sigma
    np.testing.assert_allclose(np.sqrt(np.diag(ca["matrix"])[3:6]), a["sigma"][0], rtol=1e-9)


def test_frames_csv_carries_the_frame_records_fields(tilted):
    """fit's frames.csv (occjax.fit.store) holds what locate --json holds, per frame: time,
    attitude, rvec/tvec, the position covariance, the model check's fields."""
    import csv
    import io

    from occjax.fit.store import FRAME_COLUMNS, rows_to_arrays, rows_to_csv

    _, res, _ = tilted
    rows = list(csv.DictReader(io.StringIO(rows_to_csv(res.table_rows()))))
    assert list(rows[0]) == list(FRAME_COLUMNS) and len(rows) == len(res.frames)
    for f, r in zip(res.frames, rows, strict=True):
        assert int(r["frame"]) == f["index"] and float(r["t_s"]) == pytest.approx(f["t_s"])
        assert r["status_reason"] == (f["status_reason"] or "")
        assert r["rejected_leds"] == ";".join(str(x["id"]) for x in f["rejected_leds"])
        if f["attitude_rad"] is None:
            assert r["roll_rad"] == r["tvec_z_m"] == r["cov_xy_m2"] == ""
            continue
        got = [float(r[k]) for k in ("roll_rad", "pitch_rad", "yaw_rad", "rvec_x", "rvec_y", "rvec_z")]
        np.testing.assert_allclose(got, f["attitude_rad"] + f["rvec"], rtol=1e-8)
        np.testing.assert_allclose([float(r[f"tvec_{a}_m"]) for a in "xyz"], f["tvec"], rtol=1e-8)
        c = np.asarray(f["cov_position_m2"])
        np.testing.assert_allclose(
            [float(r[k]) for k in ("cov_xy_m2", "cov_xz_m2", "cov_yz_m2")], c[[0, 0, 1], [1, 2, 2]]
        )
        assert float(r["p_value"]) == pytest.approx(f["p_value"]) and int(r["dof"]) == f["dof"]
    arr = rows_to_arrays(rows)
    assert arr["frame"].dtype == np.int64 and arr["t_s"].dtype == np.float64

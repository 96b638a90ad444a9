"""Faults injected into the shipped recording: each is flagged or repaired, never an `ok` that is
far off (issue 12: model check + hypothesis search, occjax.geometry.hypotheses)."""

import copy

import numpy as np
import pytest

from occjax.cli.locate import format_table
from occjax.locate import locate_recording


def _statuses(res):
    return [f["status"] for f in res.frames]


def _assert_no_confident_error(res):
    for f in res.frames:
        if f["status"] == "ok":
            assert f["error_m"] < max(5 * np.linalg.norm(f["sigma_m"]), 0.02), f


def _moved(rec, k, offset):
    r = copy.deepcopy(rec)
    r.leds[k]["position_m"] = np.asarray(r.leds[k]["position_m"], float) + np.asarray(offset)
    return r


def test_clean_recording_passes_unchanged(rec, decoded):
    res = locate_recording(rec, decoded=decoded)
    assert _statuses(res) == ["ok"] * 36
    # nothing rejected or repaired; the recording model may scale sigma by its pixel variance factor, and says so
    plain = lambda r: r is None or r.startswith("the recording's LED centres scatter")
    assert all(f["rejected_leds"] == [] and plain(f["status_reason"]) for f in res.frames)
    assert all(f["p_value"] > 1e-3 and f["dof"] == 4 and f["rms_px"] < 0.5 for f in res.frames)


def _swapped(rec, i, j):
    r = copy.deepcopy(rec)
    r.leds[i]["position_m"], r.leds[j]["position_m"] = rec.leds[j]["position_m"], rec.leds[i]["position_m"]
    return r


def test_two_swapped_map_entries_are_repaired_as_a_swap(rec, decoded):
    r = _swapped(rec, 0, 1)
    res = locate_recording(r, decoded=decoded)
    assert _statuses(res) == ["ok"] * 36
    for f in res.frames:
        assert sorted(x["id"] for x in f["rejected_leds"]) == sorted([r.leds[0]["id"], r.leds[1]["id"]])
        assert all(x["reason"].startswith("swapped with") for x in f["rejected_leds"])
        assert f["status_reason"].startswith("repaired")
    _assert_no_confident_error(res)


def test_a_diagonal_swap_of_a_symmetric_layout_is_ambiguous(rec, decoded):
    """The 4 LEDs form a rectangle: swapping one diagonal or the other is the same image up to a
    180 deg turn (the IMU has no yaw), with the camera at the point-mirrored position."""
    res = locate_recording(_swapped(rec, 0, 3), decoded=decoded)
    # per frame (the recording model sets the fault aside), with the decoder's 0.03 px covariances
    # a few frames' swapped-map solves come out ill-conditioned (the IMU no longer holds them)
    st = _statuses(res)
    assert set(st) <= {"ambiguous", "ill_conditioned"} and st.count("ambiguous") >= 24
    amb = next(f for f in res.frames if f["status"] == "ambiguous")
    assert "explain the frame equally well" in amb["status_reason"]


@pytest.mark.parametrize("offset_m", [0.1, 0.3, 1.0])
def test_a_moved_led_is_rejected(rec, decoded, offset_m):
    r = _moved(rec, 2, (offset_m, 0.0, 0.0))
    res = locate_recording(r, decoded=decoded)
    moved = r.leds[2]["id"]
    for f in res.frames:
        assert f["status"] in ("ok", "inconsistent")
        if f["status"] == "ok":
            assert [x["id"] for x in f["rejected_leds"]] == [moved]
            assert "residual" in f["rejected_leds"][0]["reason"]
    assert sum(s == "ok" for s in _statuses(res)) >= 30
    _assert_no_confident_error(res)


def _imu_in_degrees(rec):
    r = copy.deepcopy(rec)
    for col in ("roll_rad", "pitch_rad"):
        r.imu[col] = np.rad2deg(r.imu[col])
    return r


def test_imu_in_degrees_is_rejected(rec, decoded):
    """The IMU in degrees: the recording model is solved again without it (not set aside, as before:
    its LED centres scattered 1100x their covariance with it), every frame rejects the IMU, and the
    warning gives vision's offset from it."""
    res = locate_recording(_imu_in_degrees(rec), decoded=decoded)
    assert _statuses(res) == ["ok"] * 36
    assert res.recording is not None and "set_aside" not in res.recording
    assert res.recording["imu_rejected"]["n_frames"] == 36
    assert all(f["rejected_priors"] == ["imu"] and "IMU contradicts vision" in f["status_reason"] for f in res.frames)
    assert any("the recording model is solved without it" in w and "vision - IMU over 36 frames" in w for w in res.warnings)
    clean = locate_recording(rec, decoded=decoded)
    assert not any("IMU" in w and "contradict" in w for w in clean.warnings) and "imu_rejected" not in clean.recording
    _assert_no_confident_error(res)


def test_imu_in_degrees_is_left_out_per_frame(rec, decoded):
    """--per-frame with the IMU in degrees: the frames' vision contradicts it in every frame that tests
    it, by far more than a phone's offset, so no frame uses it (where vision cannot test it, it would
    decide the fix); the right IMU is kept."""
    res = locate_recording(_imu_in_degrees(rec), decoded=decoded, per_frame=True)
    assert any("every frame is solved without it" in w for w in res.warnings)
    assert all(f["rejected_priors"] == ["imu"] and f["status"] == "ok" for f in res.frames)
    _assert_no_confident_error(res)
    clean = locate_recording(rec, decoded=decoded, per_frame=True)
    assert not any("solved without it" in w for w in clean.warnings)
    assert all("imu" not in f["rejected_priors"] for f in clean.frames)


@pytest.mark.parametrize("focal_px", [1e6, 3 * 650.0])
def test_a_focal_length_far_from_the_recordings_is_flagged(rec, decoded, focal_px):
    res = locate_recording(rec, decoded=decoded, focal_px=focal_px)
    assert _statuses(res) == ["inconsistent"] * 36
    assert "camera.fx" in res.frames[0]["status_reason"] and res.summary()["n_ok"] == 0
    assert any("camera.fx" in w for w in res.warnings)


def test_a_reflection_decoded_as_its_source_is_rejected(rec, decoded):
    """The region that got the ID is a mirror image of the LED elsewhere in the image."""
    dec = copy.deepcopy(decoded)
    for fr in dec.frames:
        for d in fr["leds"]:
            if d["id"] == 13:
                d["center_px"] = [d["center_px"][0] + 60.0, d["center_px"][1] + 140.0]
    res = locate_recording(rec, decoded=dec)
    assert _statuses(res) == ["ok"] * 36
    assert all([x["id"] for x in f["rejected_leds"]] == [13] for f in res.frames)
    _assert_no_confident_error(res)


def test_a_wrong_id_is_corrected_from_the_decoders_alternatives(rec, decoded):
    """LED 7 decoded as 25 (a map LED out of view), with 7 among its alternatives."""
    r = copy.deepcopy(rec)
    r.leds.append({"id": 25, "position_m": np.array([2.5, 2.0, 3.0]), "diameter_m": 0.17, "tone_hz": None})
    dec = copy.deepcopy(decoded)
    for fr in dec.frames:
        for d in fr["leds"]:
            if d["id"] == 7:
                d["id"], d["alternatives"] = 25, [[25, 0.0], [7, -3.0]]
    res = locate_recording(r, decoded=dec)
    assert _statuses(res) == ["ok"] * 36
    assert all(f["rejected_leds"] == [{"id": 25, "reason": "fits as ID 7"}] for f in res.frames)
    _assert_no_confident_error(res)


def test_paper_method_reports_its_residual_and_is_checked(rec, decoded):
    res = locate_recording(rec, decoded=decoded, method="paper", paper_variant="rectified")
    assert all(f["rms_px"] is not None and f["p_value"] is not None for f in res.frames)
    r = _moved(rec, 2, (1.0, 0.0, 0.0))
    bad = locate_recording(r, decoded=decoded, method="paper", paper_variant="rectified")
    assert all(f["status"] != "ok" or f["rejected_leds"] for f in bad.frames)


def test_three_leds_without_imu_are_untestable(rec, decoded):
    r = copy.deepcopy(rec)
    r.imu = None
    dec = copy.deepcopy(decoded)
    for fr in dec.frames:
        fr["leds"] = [d for d in fr["leds"] if d["id"] != 20]
    res = locate_recording(r, decoded=dec)
    assert _statuses(res) == ["untestable"] * 36
    assert "no redundancy" in res.frames[0]["status_reason"]


def test_text_output_shows_rms_p_value_and_reason(rec, decoded):
    res = locate_recording(_moved(rec, 2, (0.3, 0.0, 0.0)), decoded=decoded)
    text = format_table(res)
    assert "rms_px" in text.splitlines()[0] and "repaired (LED 13 residual" in text


def test_a_focal_length_no_phone_has_is_flagged_without_camera_fx(rec, decoded):
    r = copy.deepcopy(rec)
    r.camera = {k: v for k, v in r.camera.items() if k not in ("fx", "fy")}
    res = locate_recording(r, decoded=decoded, focal_px=1e6)
    assert _statuses(res) == ["inconsistent"] * 36 and "field of view" in res.frames[0]["status_reason"]
    # a plausible focal passes the check, but nothing in this level recording tests it (tests/test_focal_check.py)
    plausible = locate_recording(r, decoded=decoded, focal_px=650.0)
    assert _statuses(plausible) == ["unverified"] * 36
    assert plausible.frames[0]["status_reason"].startswith("focal length untested")


def test_residuals_above_the_noise_model_scale_the_reported_sigma(rec, decoded):
    """At 0.01 px (the decoder's centres are ~0.025 px here since the local-level correction) the
    recording's chi2 exceeds the model: every frame's sigma is scaled by the variance factor and
    says so; at 0.3 px nothing is scaled."""
    base = locate_recording(rec, decoded=decoded, pixel_sigma=0.01)
    assert all(f["sigma_scale"] and f["sigma_scale"] > 1.05 for f in base.frames)
    assert "sigma scaled" in base.frames[0]["status_reason"] and any("sigma scaled" in w for w in base.warnings)
    assert all(
        f["sigma_scale"] == 1.0 for f in locate_recording(rec, decoded=decoded, pixel_sigma=0.3, per_frame=True).frames
    )


def _fault_script():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "scripts" / "model_check_faults.py"
    spec = importlib.util.spec_from_file_location("model_check_faults", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_no_fault_of_the_fault_table_comes_back_ok_far_off(rec, decoded):
    """The fault table's own faults and summary (scripts/model_check_faults.py) on 12 frames of the
    shipped recording: no ``ok`` frame off by more than max(5 sigma, 2 cm) (a plausible wrong focal
    with no camera.fx to contradict it, near-level camera: ``unverified``, occjax.focal_check)."""
    script = _fault_script()
    dec = copy.copy(decoded)
    dec.frames = decoded.frames[:12]
    table = script.faults(rec, dec)
    assert len(table) == 13 and "diagonal swap in the map" in table
    for name, (r, d, kw) in table.items():
        s = script.summarise(script.frame_rows(locate_recording(r, decoded=d, **kw), rec))
        assert s["bad_ok"] == 0, (name, s)
        if name == "focal 3x, no camera.fx":
            assert s["status_counts"] == {"unverified": 12}, s
        if name == "clean":
            assert s["flagged"] == 0 and s["repaired"] == 0
        if name == "diagonal swap in the map":
            # `ambiguous` frames report no position: counted, as flagged (the table showed 0 frames)
            amb = s["status_counts"].get("ambiguous", 0)
            assert amb >= 6 and s["flagged"] == 1.0, s


def test_the_fault_table_counts_failed_solves_as_flagged_and_frames_without_leds_not():
    """A frame whose solve failed (ill conditioned: no position) is a verdict on the faulty input,
    flagged like an ``ambiguous`` one; a frame with too few LEDs to solve is not a row."""
    from types import SimpleNamespace

    script = _fault_script()
    truth = np.zeros(4, dtype=[("frame", int), ("x_m", float), ("y_m", float), ("z_m", float)])
    truth["frame"] = range(4)
    rec = SimpleNamespace(truth=truth)
    frame = lambda k, st, pos: {
        "index": k, "status": st, "position_m": pos, "sigma_m": [0.01, 0.01, 0.01] if pos else None,
        "rejected_leds": [], "rejected_priors": [], "p_value": 0.5 if pos else None,
    }  # fmt: skip
    res = SimpleNamespace(
        frames=[
            frame(0, "ok", [0.03, 0.0, 0.0]),
            frame(1, "ill_conditioned", None),
            frame(2, "too_few_leds", None),
            frame(3, "ambiguous", None),
        ]
    )
    s = script.summarise(script.frame_rows(res, rec))
    assert s["n_frames"] == 3 and s["status_counts"] == {"ok": 1, "ill_conditioned": 1, "ambiguous": 1}
    assert s["flagged"] == 2 / 3 and s["bad_ok"] == 0 and s["ok_error_max_m"] == 0.03
    row = {**s, "scenario": "x", "fault": "clean", "first_frames": 60, "commit": "abc"}
    line = script.table([row]).splitlines()[-1]
    assert line.startswith("| x (first 60) | clean | 3 | 67 % | 0 % | 33 % | 33 % |"), line

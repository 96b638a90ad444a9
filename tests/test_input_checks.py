"""Inputs checked where they enter (issue 12 item 5), beyond LocateSettings (tests/test_locate_settings.py):
``occjax decode --max-frames``, ``occjax import --focal-px``, and the 2x boundary of a given focal
length against the recording's ``camera.fx``."""

import math

import pytest

from occjax.cli import main


@pytest.mark.parametrize("n", ["0", "-3"])
def test_decode_refuses_max_frames_below_one(default_rec, capsys, n):
    """Before, ``--max-frames 0`` (or below) decoded no frame at all, without saying why."""
    assert main(["decode", str(default_rec), "--max-frames", n]) == 1
    assert "--max-frames: must be an integer >= 1" in capsys.readouterr().err


def test_decode_recording_refuses_max_frames_below_one(rec):
    from occjax.decode import decode_recording

    with pytest.raises(ValueError, match="--max-frames"):
        decode_recording(rec, max_frames=0)
    assert len(decode_recording(rec, max_frames=1).frames) == 1


@pytest.mark.parametrize("f", [0.0, -650.0, math.nan, math.inf])
def test_import_refuses_a_focal_length_that_is_not_finite_and_positive(tmp_path, f):
    """Refused before any file is read (before, nothing checked it on import)."""
    from occjax.importer.capture import CaptureImportError, import_capture

    with pytest.raises(CaptureImportError, match="--focal-px"):
        import_capture(tmp_path / "out", leds=tmp_path / "leds.csv", photos=[tmp_path / "a.jpg"], focal_px=f)


@pytest.mark.parametrize("ratio, flagged", [(2.05, True), (1 / 2.05, True), (1.95, False), (1 / 1.95, False)])
def test_given_focal_more_than_2x_from_camera_fx_flags_every_frame(rec, ratio, flagged):
    """Beyond 2x of camera.fx: a warning and every fix ``inconsistent`` with that reason; within 2x
    the focal check decides (occjax.focal_check: neither confirms the other, ``unverified``)."""
    from occjax.locate import resolve_intrinsics
    from occjax.model_check import focal_conflict

    fx = float(rec.camera["fx"])
    msgs = []
    reason = focal_conflict(rec, resolve_intrinsics(rec, ratio * fx), msgs)
    assert (reason is not None) == flagged and len(msgs) == int(flagged)
    if flagged:
        assert f"{ratio:.3g}x the recording's camera.fx" in reason

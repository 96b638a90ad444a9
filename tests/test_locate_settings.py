"""LocateSettings: one spelling of the locate options for locate, fit and their CLIs; inputs
checked where they enter (issue 12 item 5)."""

import argparse
import math

import pytest

from occjax.cli import main
from occjax.fit.runner import FitSettings
from occjax.locate_settings import LocateSettings, add_arguments


def _parse(argv):
    p = argparse.ArgumentParser()
    add_arguments(p)
    return LocateSettings.from_args(p.parse_args(argv))


def test_cli_options_are_the_settings_fields():
    s = _parse(["--method", "paper", "--focal-px", "812.5", "--estimate-focal", "--pixel-sigma", "0.1", "--max-frames", "3"])
    assert s == LocateSettings(method="paper", focal_px=812.5, estimate_focal=True, pixel_sigma=0.1, max_frames=3)
    # no --pixel-sigma: the decoder's per-LED covariances (recording model), DEFAULT_PIXEL_SIGMA per frame
    assert _parse([]) == LocateSettings() and LocateSettings().pixel_sigma is None
    assert _parse(["--per-frame", "--motion", "static"]) == LocateSettings(per_frame=True, motion="static")
    # fit takes the same options (it lacked --estimate-focal and --pixel-sigma before)
    fp = argparse.ArgumentParser()
    add_arguments(fp)
    flags = {a.option_strings[0] for a in fp._actions if a.option_strings and a.dest != "help"}
    assert {"--estimate-focal", "--pixel-sigma", "--max-frames", "--shared-focal", "--calibration"} <= flags


@pytest.mark.parametrize(
    "kw, field",
    [
        (dict(focal_px=0.0), "--focal-px"),
        (dict(focal_px=-600.0), "--focal-px"),
        (dict(focal_px=math.inf), "--focal-px"),
        (dict(focal_px=math.nan), "--focal-px"),
        (dict(pixel_sigma=0.0), "--pixel-sigma"),
        (dict(pixel_sigma=-0.3), "--pixel-sigma"),
        (dict(pixel_sigma=math.nan), "--pixel-sigma"),
        (dict(max_frames=0), "--max-frames"),
        (dict(max_frames=-2), "--max-frames"),
        (dict(method="pnp"), "--method"),
        (dict(paper_variant="exact"), "--paper-variant"),
        (dict(weights="emcee"), "--weights"),
        (dict(motion="wobble"), "--motion"),  # emcee weights need the paper method
    ],
)
def test_bad_settings_are_refused_naming_the_option(kw, field):
    with pytest.raises(ValueError, match=field):
        LocateSettings(**kw)
    with pytest.raises(ValueError, match=field):
        FitSettings.create(**kw)  # fit checks the same


def test_cli_rejects_bad_options_before_any_work(default_rec, capsys):
    for argv, field in (
        (["--focal-px", "0"], "--focal-px"),
        (["--focal-px", "nan"], "--focal-px"),
        (["--pixel-sigma", "-1"], "--pixel-sigma"),
        (["--max-frames", "0"], "--max-frames"),
    ):
        assert main(["locate", str(default_rec), *argv]) == 1
        assert field in capsys.readouterr().err
        assert main(["fit", str(default_rec), "--out", "/nonexistent/never-written", *argv]) == 1
        assert field in capsys.readouterr().err


def test_focal_far_from_camera_fx_is_warned(default_rec):
    from occjax.io import read_recording
    from occjax.locate import locate_recording

    rec = read_recording(default_rec)
    res = locate_recording(rec, focal_px=3.0 * rec.camera["fx"], max_frames=2)
    assert any("camera.fx" in w for w in res.warnings)

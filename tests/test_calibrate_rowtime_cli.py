"""occjax calibrate --row-time on a whole-sensor flicker recording, a photo and a video file."""

import json

import cv2
import numpy as np
import pytest

from occjax.calibrate import load_calibration
from occjax.cli import main
from occjax.sim.flicker import FlickerCapture

CAP = FlickerCapture(width=800, height=600, row_time_s=27e-6, exposure_s=1 / 6000)


@pytest.fixture(scope="module")
def flicker_rec(tmp_path_factory):
    return CAP.write(tmp_path_factory.mktemp("rt") / "flicker", 3, seed=4)


def _run(capsys, *argv):
    rc = main(["calibrate", "--row-time", *map(str, argv), "--json", "--no-progress"])
    out = capsys.readouterr()
    return rc, (json.loads(out.out) if out.out.strip() else None), out.err


def test_recording_without_known_hz_uses_the_led_map(flicker_rec, capsys, tmp_path):
    rc, d, err = _run(capsys, flicker_rec, "--out", tmp_path / "cal.json")
    assert rc == 0 and d["status"] == "ok" and not err
    assert abs(d["row_time_s"] / CAP.row_time_s - 1) < 5e-4 and d["tones_hz"] == [1000.0]
    assert d["frames_used"] == 3 and d["recorded_row_time_s"] == CAP.row_time_s
    cal = load_calibration(tmp_path / "cal.json")
    assert cal["row_time_s"] == pytest.approx(d["row_time_s"]) and cal["details"]["status"] == "ok"


def test_wrong_known_hz_warns_and_says_so(flicker_rec, capsys):
    rc, d, err = _run(capsys, flicker_rec, "--known-hz", 1220)
    assert rc == 0 and d["status"] == "inconsistent"
    assert "warning:" in err and "not among the LED map's tones" in err and "disagrees with the recording" in err


def test_photo_and_video_files(tmp_path, capsys):
    rng = np.random.default_rng(9)
    photo = tmp_path / "photo.jpg"
    cv2.imwrite(str(photo), CAP.render(rng, t_frame=0.3), [cv2.IMWRITE_JPEG_QUALITY, 85])
    rc, d, _ = _run(capsys, photo, "--known-hz", 1000)
    assert rc == 0 and abs(d["row_time_s"] / CAP.row_time_s - 1) < 5e-4 and d["frames_used"] == 1
    video = tmp_path / "clip.avi"
    vw = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (CAP.width, CAP.height), False)
    assert vw.isOpened()
    for f in CAP.frames(4, seed=5):
        vw.write(f)
    vw.release()
    rc, d, _ = _run(capsys, video, "--known-hz", 1000, "--max-frames", 3)
    assert rc == 0 and d["frames_used"] == 3 and abs(d["row_time_s"] / CAP.row_time_s - 1) < 5e-4


def test_input_errors(flicker_rec, tmp_path, capsys):
    assert main(["calibrate", "--row-time", str(flicker_rec), "--max-frames", "0"]) == 1
    assert "--max-frames must be >= 1" in capsys.readouterr().err
    assert main(["calibrate", "--row-time", str(tmp_path / "nothing.jpg"), "--known-hz", "1000"]) == 1
    assert "no such recording, image or video" in capsys.readouterr().err
    photo = tmp_path / "p.png"
    cv2.imwrite(str(photo), CAP.render(np.random.default_rng(1)))
    assert main(["calibrate", "--row-time", str(photo)]) == 1  # a file has no LED map: --known-hz needed
    assert "--known-hz" in capsys.readouterr().err

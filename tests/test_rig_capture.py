"""Capture path: a synthetic video file stands in for the camera, the host build of the firmware
core for the rig; the result must be a valid recording whose LEDs and line code are the rig's and
whose frames are the video's, with a rig log of what was on when."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from occjax.cli import main as cli_main
from occjax.io import read_recording
from occjax.protocol import LineCode
from occjax.rig import ChannelConfig, Rig, sim
from occjax.rig.capture import LedPlacement, capture_recording, recording_meta
from occjax.rig.session import RigLog, parse_pairs, sweep
from tests.test_firmware_support import require_host_tier

W, H, N = 64, 48, 12


def _video(path, n=N):
    """Frames whose mean grey level encodes the frame index (10 + 15 k), MJPG in AVI."""
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (W, H))
    assert vw.isOpened()
    for k in range(n):
        img = np.full((H, W, 3), 10 + 15 * k, np.uint8)
        cv2.rectangle(img, (5 + k, 5), (15 + k, 15), (255, 255, 255), -1)
        vw.write(img)
    vw.release()
    return path


@pytest.fixture()
def host():
    require_host_tier()
    proc = sim.spawn_host()
    yield proc
    proc.close()


def test_capture_from_video_file_with_rig_log(host, tmp_path):
    video = _video(tmp_path / "cam.avi")
    with Rig(host.port) as rig:
        rig.set_ids([3, 12, 21, 30], framing="robust")
        places = [LedPlacement(k, (0.5 * k, 0.2, 2.5), 0.05) for k in range(4)]
        path = capture_recording(
            tmp_path / "rec",
            camera=str(video),
            n_frames=N,
            placements=places,
            rig=rig,
            exposure=-6,
            exposure_s=1e-4,
            fps=30.0,
            intrinsics={"fx": 50.0, "cx": 32.0, "cy": 24.0},
            grayscale=True,
        )
    rec = read_recording(path)
    assert (rec.width, rec.height, rec.n_frames) == (W, H, N)
    assert rec.scheme == "2fsook" and rec.line_code == LineCode(framing="robust")
    assert [d["id"] for d in rec.leds] == [3, 12, 21, 30]
    np.testing.assert_allclose(rec.leds[2]["position_m"], [1.0, 0.2, 2.5])
    assert rec.exposure_s == 1e-4 and rec.fps == 30.0 and rec.camera["fx"] == 50.0
    levels = [float(rec.read_frame(i).mean()) for i in range(N)]
    assert np.all(np.diff(levels) > 5), levels  # the video's frames, in order
    assert rec.read_frame(0).ndim == 2
    log = [json.loads(s) for s in rec.extra_path("rig_log.jsonl").read_text().splitlines()]
    events = [e["event"] for e in log if e["event"] != "exchange"]  # exchange: every command/answer
    assert events[0] == "config" and "start" in events and events.count("frame") == N and events[-1] == "status"
    cfg = next(e for e in log if e["event"] == "config")
    assert [c["id"] for c in cfg["channels"][:4]] == [3, 12, 21, 30]
    t = [e["t_unix_s"] for e in log if e["event"] == "frame"]
    assert np.all(np.diff(t) >= 0)
    assert any(e["event"] == "exchange" and e["command"] == "START" for e in log)
    assert rec.meta["rig"]["version"]["mcu"] == "host"


def test_capture_stops_when_the_camera_runs_out(tmp_path):
    video = _video(tmp_path / "cam.avi", n=5)
    chans = [ChannelConfig(k, "tone", 10 + k, 5, "paper", 1000.0 + 500 * k, 4000.0, 20.0) for k in range(2)]
    path = capture_recording(
        tmp_path / "rec",
        camera=str(video),
        n_frames=50,
        channels=chans,
        placements=[LedPlacement(0, (0, 0, 2)), LedPlacement(1, (1, 0, 2))],
    )
    rec = read_recording(path)
    assert rec.n_frames == 5 and rec.scheme == "tone"
    assert [d["tone_hz"] for d in rec.leds] == [1000.0, 1500.0]
    log = rec.extra_path("rig_log.jsonl").read_text()
    assert '"camera_ended"' in log and '"no rig connected"' in log


def test_recording_meta_refuses_mixed_line_codes():
    a = ChannelConfig(0, "fsk", 1, 5, "paper", 2000.0, 4000.0, 20.0)
    b = ChannelConfig(1, "fsk", 2, 5, "robust", 2000.0, 4000.0, 20.0)
    with pytest.raises(ValueError, match="differ in \\['framing'\\]"):
        recording_meta([a, b], [LedPlacement(0, (0, 0, 1)), LedPlacement(1, (1, 0, 1))])
    with pytest.raises(ValueError, match="channel 7"):
        recording_meta([a], [LedPlacement(7, (0, 0, 1))])
    with pytest.raises(ValueError, match="CH:x,y,z"):
        LedPlacement.parse("0:1,2")
    with pytest.raises(OSError, match="cannot open camera"):
        capture_recording(
            "/tmp/never", camera="/nonexistent.avi", n_frames=1, channels=[a], placements=[LedPlacement(0, (0, 0, 1))]
        )


def test_sweep_logs_each_step(host):
    log = RigLog()
    with Rig(host.port) as rig:
        steps = sweep(rig, parse_pairs("2000:4000,1500:3000") + [{"rate_hz": 30}], 0.0, log, sleep=lambda s: None)
        assert rig.get(3).f0_hz == 1500.0 and rig.get(3).rate_hz == 30.0
    assert [s["config"]["f0_hz"] for s in steps] == [2000.0, 1500.0, 1500.0]
    assert [s["epoch"] for s in steps] == [1, 2, 3]  # set while stopped, started, then restarted by each change
    with pytest.raises(ValueError, match="F0:F1"):
        parse_pairs("2000-4000")


def test_cli_end_to_end(host, tmp_path, capsys):
    video = _video(tmp_path / "cam.avi")
    port = ["rig", "--port", host.port]
    assert cli_main(port + ["ids", "5", "6", "7", "--framing", "robust", "--start"]) == 0
    assert cli_main(port + ["status"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert json.loads(out[-1])["running"] == "1"
    assert cli_main(port + ["set", "5", "mode=off"]) == 0  # (SET ALL would also move the tone's f0)
    capsys.readouterr()
    assert cli_main(port + ["set", "all", "f0=2500", "f1=5000"]) == 0
    assert json.loads(capsys.readouterr().out)["f1_hz"] == 5000.0
    rc = cli_main(
        port
        + [
            "capture",
            "--camera",
            str(video),
            "--out",
            str(tmp_path / "rec"),
            "--frames",
            "4",
            "--led",
            "0:0,0,2",
            "--led",
            "1:1,0,2",
            "--led",
            "2:0,1,2:0.1",
        ]
    )
    assert rc == 0
    rec = read_recording(json.loads(capsys.readouterr().out)["recording"])
    assert rec.n_frames == 4 and rec.line_code.f0_hz == 2500.0 and [d["id"] for d in rec.leds] == [5, 6, 7]
    assert cli_main(port + ["sweep-rate", "--rates", "10,30", "--dwell", "0", "--log", str(tmp_path / "l.jsonl")]) == 0
    lines = (tmp_path / "l.jsonl").read_text().splitlines()
    assert [json.loads(s)["event"] for s in lines] == ["before", "sweep_step", "sweep_step", "sweep_done"]
    assert cli_main(port + ["set", "0", "id=99"]) == 1
    assert "range-id" in capsys.readouterr().err
    assert cli_main(["rig", "status"]) == 2


def test_session_and_capture_scripts(host, tmp_path):
    import subprocess
    import sys

    log = tmp_path / "s.jsonl"
    root = sim.FIRMWARE_DIR.parent
    out = subprocess.run(
        [
            sys.executable,
            str(root / "scripts" / "rig_session.py"),
            "--port",
            host.port,
            "--ids",
            "5",
            "9",
            "--framing",
            "robust",
            "--pairs",
            "2000:4000,1500:3000",
            "--rates",
            "10",
            "--dwell",
            "0",
            "--log",
            str(log),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    events = [json.loads(s)["event"] for s in log.read_text().splitlines()]
    assert events.count("sweep_step") == 3 and events[-1] == "after" and "set_ids" in events
    video = _video(tmp_path / "cam.avi", n=3)
    out = subprocess.run(
        [
            sys.executable,
            str(root / "scripts" / "rig_capture.py"),
            "--port",
            host.port,
            "--camera",
            str(video),
            "--frames",
            "3",
            "--out",
            str(tmp_path / "rec"),
            "--led",
            "0:0,0,2",
            "--led",
            "1:1,0,2",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    rec = read_recording(tmp_path / "rec")
    assert rec.n_frames == 3 and [d["id"] for d in rec.leds] == [5, 9] and rec.line_code.f0_hz == 1500.0

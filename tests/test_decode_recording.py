"""Whole recordings: IDs, bad input, warnings, CLI."""

import json
import subprocess
import sys
import warnings

import numpy as np
import pytest

from occjax.decode import DecodeWarning, decode_recording
from occjax.io import read_recording, write_recording
from occjax.testing.stripes import PAPER, Led, make_recording, render

CENTRES = [(200.0, 150.0), (520.0, 310.0), (330.0, 460.0)]
RADII = [26, 22, 16]


@pytest.mark.parametrize(
    "framing,offset,fmt,q",
    [("paper", 0.01, "jpg", 70), ("robust", -0.01, "jpg", 70), ("robust", 0.004, "png", 95)],
)
def test_recording_ids(tmp_path, framing, offset, fmt, q):
    ids = [5, 12, 21] if framing == "paper" else [3, 16, 30]
    path, _ = make_recording(
        tmp_path / "rec",
        ids,
        CENTRES,
        RADII,
        framing=framing,
        n_frames=40,
        clock_offset=offset,
        steady=[((650.0, 470.0), 28)],
        frame_format=fmt,
        jpeg_quality=q,
        render_kw={"blobs": [(90, 520, 25, 0.3)], "motion_px": 2.0},
        seed=11,
    )
    res = decode_recording(read_recording(path))
    assert not res.warnings and not res.skipped
    assert len(res.tracks) == 3
    for t in res.tracks:
        assert t["status"] == "ok" and t["confidence"] > 0.99
    got = {}
    for fr in res.frames:
        for d in fr["leds"]:
            k = int(np.argmin([np.hypot(d["center_px"][0] - x, d["center_px"][1] - y) for x, y in CENTRES]))
            assert np.hypot(d["center_px"][0] - CENTRES[k][0], d["center_px"][1] - CENTRES[k][1]) < 1.0
            got.setdefault(k, set()).add(d["id"])
    assert got == {k: {ids[k]} for k in range(3)}
    doc = json.loads(res.to_json())
    led = doc["frames"][0]["leds"][0]
    assert {"track", "id", "center_px", "radius_px", "freq_hz", "symbol", "confidence"} <= set(led)
    assert {"track", "id", "freq_hz", "frames", "status"} <= set(doc["tracks"][0])


@pytest.fixture(scope="module")
def small_rec(tmp_path_factory):
    path, _ = make_recording(tmp_path_factory.mktemp("r") / "rec", [5, 12], CENTRES[:2], RADII[:2], n_frames=30, seed=2)
    return path


def test_corrupt_and_missing_frames_skipped(small_rec, tmp_path):
    import shutil

    p = tmp_path / "bad"
    shutil.copytree(small_rec, p)
    (p / "frames" / "000003.png").write_bytes(b"not a png")
    (p / "frames" / "000007.png").unlink()
    with pytest.warns(DecodeWarning, match="000003.png"):
        res = decode_recording(read_recording(p))
    assert [s["index"] for s in res.skipped] == [3, 7]
    assert "000007.png" in res.skipped[1]["name"]
    assert len(res.frames) == 28
    assert sorted(t["id"] for t in res.tracks) == [5, 12]


def test_frame_without_leds_is_empty(tmp_path):
    meta = {
        "camera": {"width": 320, "height": 240, "row_time_s": PAPER["row_time_s"]},
        "modulation": {"scheme": "2fsook"},
        "leds": [{"id": 1, "position_m": [0, 0, 2]}],
    }
    path = write_recording(tmp_path / "dark", meta, [np.full((240, 320), 8, np.uint8)] * 3)
    res = decode_recording(read_recording(path))
    assert [f["leds"] for f in res.frames] == [[], [], []]
    assert res.tracks == []


@pytest.mark.parametrize("factor", [0.6, 1.6])
def test_wrong_row_time_warns(small_rec, factor):
    rec = read_recording(small_rec)
    with pytest.warns(DecodeWarning, match="row_time_s"):
        res = decode_recording(rec, row_time_s=rec.row_time_s * factor)
    assert any("row_time_s" in w for w in res.warnings)
    assert "row_time_s" in " ".join(json.loads(res.to_json())["warnings"])
    assert all(t["status"] != "ok" or t["id"] in (5, 12) for t in res.tracks)  # never a wrong ID


def test_missing_row_time_estimated(small_rec, tmp_path):
    import shutil

    p = tmp_path / "nort"
    shutil.copytree(small_rec, p)
    meta = json.loads((p / "meta.json").read_text())
    del meta["camera"]["row_time_s"]
    (p / "meta.json").write_text(json.dumps(meta))
    with pytest.warns(DecodeWarning, match="estimated"):
        res = decode_recording(read_recording(p))
    assert abs(res.info["row_time_s"] / PAPER["row_time_s"] - 1) < 0.03
    assert sorted(t["id"] for t in res.tracks) == [5, 12]


def test_tone_recording(tmp_path):
    tones = {7: 1000.0, 8: 1500.0, 9: 2250.0}
    centres = [(200.0, 200.0), (450.0, 250.0), (650.0, 400.0)]
    drift = [1.015, 0.985, 1.01]
    leds = [
        Led(c, 24, freq_hz=f * d, phase=0.1 * k)
        for k, (c, f, d) in enumerate(zip(centres, tones.values(), drift, strict=True))
    ]
    leds.append(Led((300.0, 450.0), 25))
    frames = [render(leds=leds, row_time_s=PAPER["row_time_s"], t0=n / 30, seed=n, jpeg_quality=80) for n in range(6)]
    meta = {
        "camera": {"width": 800, "height": 600, "row_time_s": PAPER["row_time_s"]},
        "modulation": {"scheme": "tone"},
        "leds": [{"id": i, "position_m": [0, 0, 2], "tone_hz": f} for i, f in tones.items()],
    }
    res = decode_recording(read_recording(write_recording(tmp_path / "tone", meta, frames)))
    assert len(res.tracks) == 3
    for t in res.tracks:
        fr0 = res.frames[0]["leds"][[d["track"] for d in res.frames[0]["leds"]].index(t["track"])]
        k = int(np.argmin([np.hypot(fr0["center_px"][0] - x, fr0["center_px"][1] - y) for x, y in centres]))
        assert t["status"] == "ok" and t["id"] == list(tones)[k]


def test_cli_json_and_table(small_rec):
    out = subprocess.run(
        [sys.executable, "-m", "occjax", "decode", str(small_rec), "--json"], capture_output=True, text=True, check=True
    )
    doc = json.loads(out.stdout)
    assert sorted(t["id"] for t in doc["tracks"]) == [5, 12]
    assert all(isinstance(f["index"], int) for f in doc["frames"])
    out = subprocess.run(
        [sys.executable, "-m", "occjax", "decode", str(small_rec), "--frames"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert "status" in out.stdout and " ok " in out.stdout
    bad = subprocess.run([sys.executable, "-m", "occjax", "decode", "/nonexistent/rec"], capture_output=True, text=True)
    assert bad.returncode != 0 and "nonexistent" in bad.stderr


def test_warnings_are_python_warnings(small_rec):
    rec = read_recording(small_rec)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        decode_recording(rec, row_time_s=rec.row_time_s * 1.6)
    assert any(issubclass(x.category, DecodeWarning) for x in w)

"""Recording format: round trip and one failing case per kind of bad input."""

import json
import shutil

import cv2
import numpy as np
import pytest

from occjax.io import FrameError, RecordingError, read_recording, write_recording


def _meta(**over):
    m = {
        "camera": {"width": 40, "height": 30, "fx": 50.0, "cx": 20.0, "cy": 15.0},
        "row_time_s": 41.7e-6,
        "exposure_s": 1 / 8000,
        "fps": 20.0,
        "modulation": {"scheme": "2fsook", "framing": "robust"},
        "leds": [{"id": 3, "position_m": [0.0, 0.0, 2.0], "diameter_m": 0.17}, {"id": 9, "position_m": [0.5, 0, 2]}],
    }
    m.update(over)
    return m


def _frames(n=3, shape=(30, 40)):
    rng = np.random.default_rng(0)
    return [rng.integers(0, 255, shape, dtype=np.uint8) for _ in range(n)]


@pytest.fixture
def rec_dir(tmp_path):
    imu = {"frame": [0, 1, 2], "t_s": [0, 0.05, 0.1], "roll_rad": [0.01, 0.02, 0.0], "pitch_rad": [0, 0, 0.1]}
    truth = {"frame": [0, 1, 2], "x_m": [0, 1, 2], "y_m": [0, 0, 0], "z_m": [0.5, 0.5, 0.5]}
    return write_recording(tmp_path / "rec", _meta(), _frames(), imu=imu, truth=truth, extra_files={"notes.txt": "hi"})


def test_round_trip(rec_dir):
    rec = read_recording(rec_dir)
    assert (rec.width, rec.height, rec.n_frames) == (40, 30, 3)
    assert rec.camera["fy"] == 50.0 and rec.camera["k1"] == 0.0
    assert rec.line_code.framing == "robust" and rec.line_code.f0_hz == 2000.0
    np.testing.assert_array_equal(rec.read_frame(1), _frames()[1])
    np.testing.assert_array_equal(rec.led_positions()[9], [0.5, 0, 2])
    assert rec.imu["pitch_rad"][2] == 0.1 and np.isnan(rec.imu["yaw_rad"]).all()
    assert rec.truth["x_m"].tolist() == [0, 1, 2]
    assert [i for i, _ in rec.iter_frames()] == [0, 1, 2]
    assert rec.extra_path("notes.txt").read_text() == "hi"
    assert not [p for p in rec_dir.parent.iterdir() if p.name.startswith(".")]  # no temp left


def test_jpeg_16bit_colour_and_list_frames(tmp_path):
    rec = read_recording(write_recording(tmp_path / "j", _meta(), _frames(2, (30, 40, 3)), frame_format="jpg"))
    assert rec.read_frame(0).shape == (30, 40, 3)
    d = tmp_path / "l"
    d.mkdir()
    img16 = np.arange(1200, dtype=np.uint16).reshape(30, 40) * 50
    cv2.imwrite(str(d / "a.png"), img16)
    (d / "meta.json").write_text(json.dumps({**_meta(), "format": "occjax-recording/1", "frames": ["a.png"]}))
    out = read_recording(d).read_frame(0)
    assert out.dtype == np.uint16 and np.array_equal(out, img16)


def test_video_frames(tmp_path):
    d = tmp_path / "v"
    d.mkdir()
    w = cv2.VideoWriter(str(d / "c.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 20, (40, 30))
    for f in _frames(4, (30, 40, 3)):
        w.write(f)
    w.release()
    (d / "meta.json").write_text(json.dumps({**_meta(), "format": "occjax-recording/1", "frames": {"video": "c.avi"}}))
    rec = read_recording(d)
    assert rec.n_frames == 4
    frames = list(rec.iter_frames())
    assert len(frames) == 4 and all(isinstance(f, np.ndarray) for _, f in frames)
    assert rec.read_frame(2).shape == (30, 40, 3)


def _edit(rec_dir, fn):
    m = json.loads((rec_dir / "meta.json").read_text())
    fn(m)
    (rec_dir / "meta.json").write_text(json.dumps(m))


BAD_META = [
    ("format", lambda m: m.pop("format"), "format"),
    ("version", lambda m: m.update(format="occjax-recording/9"), "unknown format version"),
    ("width", lambda m: m["camera"].pop("width"), "camera.width"),
    ("width type", lambda m: m["camera"].update(width="40"), "camera.width"),
    ("fx negative", lambda m: m["camera"].update(fx=-1), "camera.fx"),
    ("scheme", lambda m: m["modulation"].update(scheme="ook"), "modulation.scheme"),
    ("framing", lambda m: m["modulation"].update(framing="x"), "modulation.framing"),
    ("leds", lambda m: m.update(leds=[]), "leds"),
    ("led pos", lambda m: m["leds"][0].update(position_m=[0, 1]), "leds[0].position_m"),
    ("led id dup", lambda m: m["leds"][1].update(id=3), "duplicate"),
    ("led id bits", lambda m: m["leds"][1].update(id=99), "id_bits"),
    ("tone", lambda m: m["modulation"].update(scheme="tone"), "tone_hz"),
    ("readout", lambda m: m.update(readout_axis="diag"), "readout_axis"),
    ("frames", lambda m: m.pop("frames"), "frames"),
    ("pattern", lambda m: m["frames"].update(pattern="frames/x.png"), "frames.pattern"),
    ("nan", lambda m: m.update(row_time_s=float("nan")), "row_time_s"),
]


@pytest.mark.parametrize("name,edit,expect", BAD_META, ids=[b[0] for b in BAD_META])
def test_bad_meta_names_file_and_field(rec_dir, name, edit, expect):
    _edit(rec_dir, edit)
    with pytest.raises(RecordingError, match="meta.json") as exc:
        read_recording(rec_dir)
    assert expect in str(exc.value)


def test_not_json_and_missing_meta(rec_dir, tmp_path):
    (rec_dir / "meta.json").write_text("{nope")
    with pytest.raises(RecordingError, match="not valid JSON"):
        read_recording(rec_dir)
    (tmp_path / "empty").mkdir()
    with pytest.raises(RecordingError, match="meta.json: missing"):
        read_recording(tmp_path / "empty")


@pytest.mark.parametrize(
    "csv_text,expect",
    [
        ("frame,t_s,roll_rad\n0,0,0\n", "missing column"),
        ("frame,t_s,roll_rad,pitch_rad\n0,0,nan,0\n", "not finite"),
        ("frame,t_s,roll_rad,pitch_rad\n0,0,abc,0\n", "not a number"),
        ("frame,t_s,roll_rad,pitch_rad\n0,0,0\n", "values for"),
    ],
)
def test_bad_csv(rec_dir, csv_text, expect):
    (rec_dir / "imu.csv").write_text(csv_text)
    with pytest.raises(RecordingError, match=expect) as exc:
        read_recording(rec_dir)
    assert "imu.csv" in str(exc.value)


@pytest.mark.parametrize("name", ["imu.csv", "truth.csv"])
def test_duplicate_frame_rows_are_errors_naming_file_and_frame(rec_dir, name):
    text = {
        "imu.csv": "frame,t_s,roll_rad,pitch_rad\n0,0,0,0\n1,0.05,0,0\n2,0.1,0,0\n1,0.05,0,0\n",
        "truth.csv": "frame,x_m,y_m,z_m\n2,0,0,1\n0,0,0,1\n2,0,0,1.1\n",
    }[name]
    (rec_dir / name).write_text(text)
    with pytest.raises(RecordingError) as exc:
        read_recording(rec_dir)
    msg = str(exc.value)
    dup = {"imu.csv": 1, "truth.csv": 2}[name]
    assert name in msg and f"frame {dup} appears 2 times" in msg
    assert {"imu.csv": "lines [3, 5]", "truth.csv": "lines [2, 4]"}[name] in msg
    # the same rows without the duplicate are accepted
    lines = text.splitlines()
    keep = lines[:-1] if name == "imu.csv" else [lines[0], lines[1], lines[2]]
    (rec_dir / name).write_text("\n".join(keep) + "\n")
    assert len(getattr(read_recording(rec_dir), name.split(".")[0])) == len(keep) - 1


def test_missing_and_corrupt_frames_are_named_and_skipped(rec_dir):
    (rec_dir / "frames" / "000001.png").unlink()
    (rec_dir / "frames" / "000002.png").write_bytes(b"not a png")
    rec = read_recording(rec_dir)
    with pytest.raises(FrameError, match="000001.png"):
        rec.read_frame(1)
    got = dict(rec.iter_frames())
    assert isinstance(got[0], np.ndarray)
    assert isinstance(got[1], FrameError) and "not found" in str(got[1])
    assert isinstance(got[2], FrameError) and got[2].name == "frames/000002.png"


def test_wrong_frame_size(rec_dir):
    cv2.imwrite(str(rec_dir / "frames" / "000000.png"), np.zeros((10, 10), np.uint8))
    with pytest.raises(FrameError, match="differs from camera"):
        read_recording(rec_dir).read_frame(0)


def test_atomic_writer_leaves_nothing_on_crash(tmp_path):
    def frames():
        yield np.zeros((30, 40), np.uint8)
        raise RuntimeError("camera unplugged")

    with pytest.raises(RuntimeError):
        write_recording(tmp_path / "crash", _meta(), frames())
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ValueError, match="dtype"):
        write_recording(tmp_path / "f", _meta(), [np.zeros((30, 40), np.float32)])
    assert list(tmp_path.iterdir()) == []


def test_overwrite_guard(rec_dir):
    with pytest.raises(FileExistsError):
        write_recording(rec_dir, _meta(), _frames())
    write_recording(rec_dir, _meta(), _frames(1), overwrite=True)
    assert read_recording(rec_dir).n_frames == 1
    shutil.rmtree(rec_dir)


def test_npy_stack_round_trip_and_read_pool(tmp_path):
    frames = _frames(5)
    d = write_recording(tmp_path / "n", _meta(), frames, frame_format="npy")
    assert json.loads((d / "meta.json").read_text())["frames"] == {"npy": "frames.npy"}
    assert np.array_equal(np.load(d / "frames.npy"), np.stack(frames))  # a plain .npy any tool reads
    rec = read_recording(d)
    assert rec.n_frames == 5 and np.array_equal(rec.read_frame(3), frames[3])
    png = read_recording(write_recording(tmp_path / "p", _meta(), frames))
    for r in (rec, png):
        for workers in (0, 1, 3):
            got = list(r.iter_frames(workers=workers))
            assert [i for i, _ in got] == list(range(5))
            assert all(np.array_equal(img, frames[i]) for i, img in got)
    colour = write_recording(tmp_path / "c", _meta(), _frames(2, (30, 40, 3)), frame_format="npy")
    assert read_recording(colour).read_frame(1).shape == (30, 40, 3)
    with pytest.raises(ValueError, match="frame 1"):
        write_recording(tmp_path / "mixed", _meta(), [frames[0], frames[0][:-1]], frame_format="npy")


def _npy_rec(tmp_path, arr=None, raw=None):
    d = tmp_path / "bad"
    d.mkdir(exist_ok=True)
    (d / "meta.json").write_text(json.dumps({**_meta(), "format": "occjax-recording/1", "frames": {"npy": "f.npy"}}))
    if arr is not None:
        np.save(d / "f.npy", arr)
    if raw is not None:
        (d / "f.npy").write_bytes(raw)
    return d


@pytest.mark.parametrize(
    "arr, raw, expect",
    [
        (None, None, "not found"),
        (np.zeros((2, 30, 41), np.uint8), None, r"shape \(2, 30, 41\)"),
        (np.zeros((2, 30, 40), np.float32), None, "dtype float32"),
        (np.zeros((2, 30, 40, 4), np.uint8), None, "shape"),
        (None, b"not an npy file", "not a readable .npy"),
    ],
)
def test_npy_stack_validation_names_the_field(tmp_path, arr, raw, expect):
    with pytest.raises(RecordingError, match=rf"frames\.npy.*{expect}"):
        read_recording(_npy_rec(tmp_path, arr, raw))


def test_truncated_npy_stack_is_refused(tmp_path):
    d = _npy_rec(tmp_path, np.zeros((3, 30, 40), np.uint8))
    data = (d / "f.npy").read_bytes()
    (d / "f.npy").write_bytes(data[: len(data) - 100])
    with pytest.raises(RecordingError, match="frames.npy"):
        read_recording(d)


def test_read_pool_keeps_order_and_errors_and_stops_early(rec_dir):
    import threading

    (rec_dir / "frames" / "000001.png").unlink()
    rec = read_recording(rec_dir)
    got = list(rec.iter_frames(workers=2))
    assert [i for i, _ in got] == [0, 1, 2]
    assert isinstance(got[1][1], FrameError) and "000001.png" in str(got[1][1])
    it = rec.iter_frames(workers=2)
    next(it)
    it.close()  # an abandoned stream leaves no reader thread behind
    assert not [t for t in threading.enumerate() if t.name.startswith("occjax-read")]


def test_simulate_cli_writes_the_npy_stack_with_the_png_recordings_frames(tmp_path):
    from occjax.cli import main

    args = ["simulate", "--scenario", "paper-table3", "--frames", "3", "--seed", "4", "--out"]
    assert main([*args, str(tmp_path / "png")]) == 0
    assert main([*args, str(tmp_path / "npy"), "--npy"]) == 0
    png, npy = read_recording(tmp_path / "png"), read_recording(tmp_path / "npy")
    assert npy.meta["frames"] == {"npy": "frames.npy"} and (tmp_path / "npy" / "frames.npy").is_file()
    assert not (tmp_path / "npy" / "frames").exists()
    for (_, a), (_, b) in zip(png.iter_frames(), npy.iter_frames(), strict=True):
        np.testing.assert_array_equal(a, b)  # PNG is lossless: the same pixels
    assert main([*args, str(tmp_path / "both"), "--npy", "--jpeg", "90"]) == 1

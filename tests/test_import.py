"""occjax import: EXIF reader (against Pillow-written files and the real Lumia photos), the phone ->
camera attitude conversion (a synthetic known rotation through every sensor-log format), video
frame times, LED maps, validation messages, and the CLI on real photos."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from occjax.cli import main
from occjax.geometry.rotation import attitude_to_R_wc
from occjax.importer import (
    CaptureImportError,
    LedMapError,
    SensorLogError,
    capture_time,
    detect_format,
    image_size,
    import_capture,
    read_exif,
    read_led_map,
    read_sensor_log,
)
from occjax.importer.attitude import camera_axes, parse_axes, roll_pitch_from_up
from occjax.io import read_recording

PIL = pytest.importorskip("PIL.Image")  # matplotlib depends on Pillow: an independent EXIF writer
REAL = Path("/work/wt/shared/real/luxapose-chandelier0")
G = 9.80665
T0 = 1_709_287_200.0  # 2024-03-01 10:00:00 UTC


def _jpeg(path, w=40, h=30, **tags):
    """A small JPEG whose EXIF Pillow writes (tags by name: Model, Orientation, FocalLength ...)."""
    from PIL import Image

    ids = {"Make": 0x010F, "Model": 0x0110, "Orientation": 0x0112}
    sub_ids = {
        "ExposureTime": 0x829A,
        "DateTimeOriginal": 0x9003,
        "OffsetTimeOriginal": 0x9011,
        "SubSecTimeOriginal": 0x9291,
        "FocalLength": 0x920A,
        "FocalLengthIn35mmFilm": 0xA405,
    }
    ex = Image.Exif()
    sub = ex.get_ifd(0x8769)
    for k, v in tags.items():
        (ex if k in ids else sub)[ids.get(k) or sub_ids[k]] = v
    Image.fromarray(np.full((h, w, 3), 90, np.uint8)).save(path, exif=ex)
    return path


def _exif_time(t):
    """EXIF tags for T0 + t (t rounded to the millisecond: SubSecTimeOriginal has 3 digits)."""
    import datetime as dt

    ms = int(round(t * 1000))
    d = dt.datetime.fromtimestamp(T0 + ms // 1000, dt.UTC)
    return {
        "DateTimeOriginal": d.strftime("%Y:%m:%d %H:%M:%S"),
        "SubSecTimeOriginal": f"{ms % 1000:03d}",
        "OffsetTimeOriginal": "+00:00",
    }


def test_exif_reader_matches_pillow_written_tags(tmp_path):
    p = _jpeg(
        tmp_path / "a.jpg",
        Make="Google",
        Model="Pixel 3",
        Orientation=6,
        ExposureTime=0.0001,
        FocalLength=4.44,
        FocalLengthIn35mmFilm=28,
        DateTimeOriginal="2024:03:01 12:00:05",
        SubSecTimeOriginal="250",
        OffsetTimeOriginal="+02:00",
    )
    t = read_exif(p)
    assert t["Make"] == "Google" and t["Model"] == "Pixel 3" and t["Orientation"] == 6
    assert t["FocalLength"] == pytest.approx(4.44) and t["ExposureTime"] == pytest.approx(1e-4)
    assert t["FocalLengthIn35mmFilm"] == 28
    assert capture_time(t) == (pytest.approx(T0 + 5.25), True)  # 12:00:05.250 at +02:00 = 10:00:05.25 UTC
    assert image_size(p) == (40, 30)
    plain = tmp_path / "plain.jpg"
    PIL.fromarray(np.zeros((5, 7), np.uint8)).save(plain)
    assert read_exif(plain) == {} and image_size(plain) == (7, 5)
    (tmp_path / "x.jpg").write_bytes(b"not a jpeg")
    with pytest.raises(ValueError, match="x.jpg: not a JPEG"):
        read_exif(tmp_path / "x.jpg")


@pytest.mark.skipif(not REAL.is_dir(), reason="the shared real photos are not on this machine")
def test_exif_reader_on_the_real_lumia_photos_agrees_with_pillow():
    from PIL import Image

    from occjax.importer.exif import TAGS

    number = {name: tag for tag, name in TAGS.items()}
    for f in sorted(REAL.glob("*.jpg")):
        ours = read_exif(f)
        ex = Image.open(f).getexif()
        theirs = {**dict(ex), **dict(ex.get_ifd(0x8769))}
        assert ours["Model"] == "Lumia 1020" and ours["Orientation"] == 1 and ours["ExposureTime"] == 6e-05
        assert image_size(f) == (4352, 7712)
        for name, v in ours.items():
            assert theirs[number[name]] == (pytest.approx(v) if isinstance(v, float) else v), name


def test_camera_axes_from_the_stored_orientation():
    R, axis, _ = camera_axes(4000, 3000, 6)  # landscape as the sensor reads it (tag only for display)
    np.testing.assert_array_equal(R, parse_axes("-y,-x")) and axis == "rows"
    assert axis == "rows" and np.allclose(R @ R.T, np.eye(3)) and np.linalg.det(R) == pytest.approx(1)
    R, axis, _ = camera_axes(3000, 4000, 1)  # turned upright by the phone (the Lumia photos)
    assert axis == "cols" and np.allclose(R, parse_axes("x,-y"))
    with pytest.raises(ValueError, match="ambiguous"):
        camera_axes(3000, 4000, 6)
    with pytest.raises(ValueError, match="perpendicular"):
        parse_axes("x,-x")
    # by hand: rear camera facing the ceiling (screen down) is level: roll = pitch = 0; phone
    # upright in front of the face (camera horizontal, stored x axis pointing down): pitch 90 deg
    R = parse_axes("-y,-x")
    r, p = roll_pitch_from_up((R.T @ [0.0, 0.0, -1.0])[None])
    assert abs(r[0]) < 1e-12 and abs(p[0]) < 1e-12
    r, p = roll_pitch_from_up((R.T @ [0.0, 1.0, 0.0])[None])
    assert p[0] == pytest.approx(np.pi / 2)
    R_wc = np.asarray(attitude_to_R_wc(r[0], p[0]))
    np.testing.assert_allclose(R_wc @ [1.0, 0, 0], [0, 0, -1], atol=1e-12)  # image x points down


# -- a synthetic capture with a known attitude --------------------------------------------------------


def _truth(t):
    """Camera attitude in the LED map's frame (smooth, within +-35 deg)."""
    return 0.3 * np.sin(0.7 * t) + 0.05, 0.2 * np.cos(0.5 * t) + 0.1, 0.5 * t - 0.4


HEADING_DEG = 30.0  # compass bearing of the map's +x axis: the map is ENU turned by 90 - 30 = 60 deg


def _device_rotations(t, R_dc):
    """R_wd (device -> ENU world) of the phone carrying the camera with the attitude _truth(t)."""
    a = np.radians(90.0 - HEADING_DEG)
    Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])
    return Rz @ np.asarray(attitude_to_R_wc(*_truth(np.asarray(t)))) @ R_dc.T


def _quat_wxyz(R):
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(R).as_quat().T
    return np.stack([w, x, y, z], 1)


def _photos(tmp_path, n=8, seed=0):
    rng = np.random.default_rng(seed)
    t = np.round(np.sort(rng.uniform(0.3, 9.0, n)), 3)
    files = [
        _jpeg(tmp_path / f"IMG_{k:03d}.jpg", Model="Pixel 3", FocalLength=4.44, **_exif_time(tk))
        for k, tk in enumerate(t)
    ]
    return files, t


def _leds(tmp_path, scheme="2fsook"):
    p = tmp_path / "leds.csv"
    tone = ",tone_hz" if scheme == "tone" else ""
    rows = [
        f"{i},{x},{y},2.5" + (f",{1000 + 500 * i}" if tone else "")
        for i, (x, y) in enumerate([(0, 0), (1, 0), (0, 1)], 1)
    ]
    p.write_text(f"id,x_m,y_m,z_m{tone}\n" + "\n".join(rows) + "\n")
    return p


def _check_imu(rec, t, *, yaw=True, tol=2e-4):
    imu = rec.imu
    assert imu is not None and len(imu) == len(t)
    r, p, y = _truth(t[imu["frame"].astype(int)])
    np.testing.assert_allclose(imu["roll_rad"], r, atol=tol)
    np.testing.assert_allclose(imu["pitch_rad"], p, atol=tol)
    np.testing.assert_allclose(imu["t_s"], t - t[0], atol=1e-6)
    if yaw:
        np.testing.assert_allclose(np.angle(np.exp(1j * (imu["yaw_rad"] - y))), 0, atol=tol)


def _write_csv(path, header, cols):
    lines = [",".join(header)] + [",".join(repr(float(v)) for v in row) for row in np.column_stack(cols)]
    path.write_text("\n".join(lines) + "\n")


def test_sensor_logger_zip_gives_the_known_attitude(tmp_path):
    """Sensor Logger (Android): Gravity.csv + Orientation.csv + Gyroscope.csv at 100 Hz, columns
    in another order than usual, zipped; photos with UTC EXIF times (ms)."""
    files, t = _photos(tmp_path)
    R_dc = parse_axes("-y,-x")  # 40x30 stored landscape
    ts = np.arange(0.0, 10.0, 0.01)
    R_wd = _device_rotations(ts, R_dc)
    up = np.einsum("nij,j->ni", np.swapaxes(R_wd, 1, 2), [0, 0, G])  # Android gravity: points up
    ns = (T0 + ts) * 1e9
    d = tmp_path / "log"
    d.mkdir()
    _write_csv(d / "Gravity.csv", ["time", "seconds_elapsed", "z", "y", "x"], [ns, ts, up[:, 2], up[:, 1], up[:, 0]])
    q = _quat_wxyz(R_wd)
    _write_csv(
        d / "Orientation.csv",
        ["time", "seconds_elapsed", "qz", "qy", "qx", "qw"],
        [ns, ts, q[:, 3], q[:, 2], q[:, 1], q[:, 0]],
    )
    _write_csv(
        d / "Gyroscope.csv", ["time", "seconds_elapsed", "x", "y", "z"], [ns, ts, 0 * ts + 0.1, 0 * ts, 0 * ts - 0.2]
    )
    (d / "Metadata.csv").write_text("version,device name,recording time,platform\n3,Pixel 3,2024-03-01,android\n")
    z = tmp_path / "log.zip"
    with zipfile.ZipFile(z, "w") as zf:
        for f in d.iterdir():
            zf.write(f, f"2024-03-01_10-00-00/{f.name}")
    assert detect_format(z) == "sensorlogger"
    path, info = import_capture(
        tmp_path / "rec", leds=_leds(tmp_path), photos=files, sensors=z, map_heading_deg=HEADING_DEG
    )
    rec = read_recording(path)
    _check_imu(rec, t)
    assert info["sensor_log"]["alignment"] == "both clocks are UTC" and info["sensor_log"]["offset_s"] == 0.0
    assert rec.readout_axis == "rows" and rec.meta["import"]["frame_times"].endswith("SubSecTimeOriginal")
    # focal length: EXIF 4.44 mm / 1.4 um (Pixel 3, device database) scaled from 4032 to 40 px
    assert rec.camera["fx"] == pytest.approx(4.44 / 1.4e-3 * 40 / 4032)
    gyro = np.loadtxt(path / "gyro.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(gyro[:, 2:], np.tile(np.array([0.1, 0, -0.2]) @ R_dc, (len(t), 1)), atol=1e-12)
    assert [f.read_bytes() for f in files] == [(path / n).read_bytes() for n in rec.frame_names()]  # not re-encoded


def test_ios_sensor_logger_and_sensorlog_are_sign_flipped_and_quaternions_checked(tmp_path):
    files, t = _photos(tmp_path)
    R_dc = parse_axes("-y,-x")
    ts = np.arange(0.0, 10.0, 0.02)
    R_wd = _device_rotations(ts, R_dc)
    down = -np.einsum("nij,j->ni", np.swapaxes(R_wd, 1, 2), [0, 0, G])  # iOS gravity points down
    d = tmp_path / "ios"
    d.mkdir()
    _write_csv(d / "Gravity.csv", ["time", "seconds_elapsed", "x", "y", "z"], [(T0 + ts) * 1e9, ts, *down.T])
    (d / "Metadata.csv").write_text("version,device name,recording time,platform\n3,iPhone,2024-03-01,ios\n")
    path, info = import_capture(tmp_path / "a", leds=_leds(tmp_path), photos=files, sensors=d)
    _check_imu(read_recording(path), t, yaw=False)
    assert any("sign-flipped" in w for w in info["warnings"])
    # SensorLog (iOS): gravity in g pointing down, quaternions given world -> device (the
    # importer must notice against gravity), loggingTime with a zone offset
    import datetime as dt

    stamp = [
        dt.datetime.fromtimestamp(T0 + x, dt.timezone(dt.timedelta(hours=-5))).strftime("%Y-%m-%d %H:%M:%S.%f")[:-3]
        + " -0500"
        for x in ts
    ]
    qw2d = _quat_wxyz(np.swapaxes(R_wd, 1, 2))
    head = "loggingTime(txt),motionTimestamp_sinceReboot(s),motionGravityX(G),motionGravityY(G),motionGravityZ(G),motionQuaternionX(R),motionQuaternionY(R),motionQuaternionZ(R),motionQuaternionW(R)"
    lines = [head] + [
        f"{s},{100 + x},{g[0] / G},{g[1] / G},{g[2] / G},{q[1]},{q[2]},{q[3]},{q[0]}"
        for s, x, g, q in zip(stamp, ts, down, qw2d, strict=True)
    ]
    f = tmp_path / "sensorlog.csv"
    f.write_text("\n".join(lines) + "\n")
    assert detect_format(f) == "sensorlog"
    path, info = import_capture(
        tmp_path / "b", leds=_leds(tmp_path), photos=files, sensors=f, map_heading_deg=HEADING_DEG
    )
    _check_imu(read_recording(path), t, tol=3e-4)
    assert any("world to device" in w for w in info["warnings"])


def test_accelerometer_logs_phyphox_and_gnsslogger(tmp_path):
    """Accelerometer-only logs (gravity + hand shake at 9 Hz): the window mean removes the shake."""
    files, t = _photos(tmp_path)
    R_dc = parse_axes("-y,-x")
    ts = np.arange(0.0, 10.0, 0.005)
    R_wd = _device_rotations(ts, R_dc)
    acc = np.einsum("nij,j->ni", np.swapaxes(R_wd, 1, 2), [0, 0, G]) + 0.3 * np.sin(2 * np.pi * 9 * ts)[:, None] * [
        1,
        -1,
        0.5,
    ]
    ph = tmp_path / "phyphox.csv"
    ph.write_text(
        '"Time (s)";"Acceleration x (m/s^2)";"Acceleration y (m/s^2)";"Acceleration z (m/s^2)";"Absolute acceleration (m/s^2)"\n'
        + "".join(
            f"{x:.6f};{a[0]:.6f};{a[1]:.6f};{a[2]:.6f};{np.linalg.norm(a):.6f}\n".replace(".", ",")
            for x, a in zip(ts, acc, strict=True)
        )
    )
    assert detect_format(ph) == "phyphox"
    path, info = import_capture(
        tmp_path / "p", leds=_leds(tmp_path), photos=files, sensors=ph, sensor_time_offset_s=-T0
    )
    # the 0.2 s window leaves 0.3 m/s^2 x |sinc(9 Hz x 0.2 s)| = 0.031 m/s^2 of the shake, 3.2 mrad of tilt
    _check_imu(read_recording(path), t, yaw=False, tol=5e-3)
    assert info["sensor_log"]["alignment"] == "given"
    gl = tmp_path / "gnss_log.txt"
    rows = ["# Header", "# Accel,utcTimeMillis,elapsedRealtimeNanos,AccelXMps2,AccelYMps2,AccelZMps2"]
    rows += [
        f"UncalAccel,{(T0 + x) * 1e3:.0f},{int(x * 1e9)},{a[0] + 0.05},{a[1]},{a[2]},0.05,0.0,0.0"
        for x, a in zip(ts, acc, strict=True)
    ]
    rows += ["Fix,GPS,1,2,3"] + [f"Gyro,{(T0 + x) * 1e3:.0f},5,0.1,0.2,0.3" for x in (0.0, 5.0, 10.0)]
    gl.write_text("\n".join(rows) + "\n")
    assert detect_format(gl) == "gnsslogger"
    path, _ = import_capture(tmp_path / "g", leds=_leds(tmp_path), photos=files, sensors=gl)
    _check_imu(read_recording(path), t, yaw=False, tol=5e-3)


def test_video_frame_times_and_a_generic_log(tmp_path):
    import cv2

    v = tmp_path / "clip.avi"
    w = cv2.VideoWriter(str(v), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (64, 48))
    for k in range(12):
        w.write(np.full((48, 64, 3), 20 * k, np.uint8))
    w.release()
    ts = np.arange(0.0, 2.0, 0.01)
    R_dc = parse_axes("-y,-x")
    R_wd = _device_rotations(ts, R_dc)
    q = _quat_wxyz(R_wd)
    _write_csv(tmp_path / "att.csv", ["t_s", "qw", "qx", "qy", "qz"], [ts, *q.T])
    path, info = import_capture(
        tmp_path / "rec",
        leds=_leds(tmp_path),
        video=v,
        sensors=tmp_path / "att.csv",
        map_heading_deg=HEADING_DEG,
        focal_px=70.0,
    )
    rec = read_recording(path)
    assert rec.n_frames == 12 and rec.fps == pytest.approx(10.0) and rec.camera["fx"] == 70.0
    ft = np.loadtxt(path / "frame_times.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(ft[:, 1], np.arange(12) / 10.0, atol=1e-6)
    _check_imu_video = rec.imu
    r, p, y = _truth(np.arange(12) / 10.0)
    np.testing.assert_allclose(_check_imu_video["roll_rad"], r, atol=2e-4)
    np.testing.assert_allclose(_check_imu_video["yaw_rad"], y, atol=2e-4)
    assert any("device-to-world" in x for x in info["warnings"]) and "assumed" in info["sensor_log"]["alignment"]
    assert np.array_equal(rec.read_frame(3)[0, 0], rec.read_frame(3)[0, 0])


def test_led_map_and_sensor_log_errors_name_file_line_and_column(tmp_path):
    p = tmp_path / "m.csv"
    p.write_text("id,x_in,y_in,z_in\n1,10,20,100\n")
    assert read_led_map(p, units="in")[0]["position_m"] == pytest.approx([0.254, 0.508, 2.54])
    for text, msg in (
        ("id,x,y\n1,2,3\n", r"missing column\(s\) \['z'\]"),
        ("id,x,y,z\n1,2,3,4\n1,0,0,1\n", "line 3: duplicate id 1 \\(first on line 2\\)"),
        ("id,x,y,z\n1,2,abc,4\n", "line 2, column 'y': not a number: 'abc'"),
        ("id,x,y,z\n1.5,2,3,4\n", "line 2, column 'id'"),
    ):
        p.write_text(text)
        with pytest.raises(LedMapError, match=msg):
            read_led_map(p)
    p.write_text("id,x,y,z\n1,0,0,2\n")
    with pytest.raises(LedMapError, match="tone_hz"):
        read_led_map(p, scheme="tone")
    g = tmp_path / "g.csv"
    g.write_text("t_s,up_x,up_y,up_z\n0,0,0,1\n0.1,0,zz,1\n")
    with pytest.raises(SensorLogError, match="g.csv: line 3, column 'up_y': not a number"):
        read_sensor_log(g)
    g.write_text("t_s,foo\n0,1\n1,2\n")
    with pytest.raises(SensorLogError, match="needs up_x"):
        read_sensor_log(g, "generic")
    with pytest.raises(SensorLogError, match="not found"):
        read_sensor_log(tmp_path / "nope.csv")
    files, t = _photos(tmp_path, n=2)
    _write_csv(g, ["t_s", "up_x", "up_y", "up_z"], [np.array([100.0, 101.0]), [0, 0], [0, 0], [1, 1]])
    with pytest.raises(CaptureImportError, match="covers none of the frame times"):
        import_capture(tmp_path / "r", leds=p, photos=files, sensors=g, sensor_time_offset_s=0.0)
    _jpeg(tmp_path / "big.jpg", w=50, h=30)
    with pytest.raises(CaptureImportError, match="big.jpg: 50x30 differs"):
        import_capture(tmp_path / "r", leds=p, photos=[files[0], tmp_path / "big.jpg"])


@pytest.mark.skipif(not REAL.is_dir(), reason="the shared real photos are not on this machine")
def test_cli_imports_the_real_lumia_photos_and_they_decode(tmp_path, capsys):
    leds = tmp_path / "leds.csv"  # Luxapose's chandelier0 map, inches (README of the photos)
    leds.write_text(
        "id,x_in,y_in,z_in,tone_hz\n1,31.75,-19.25,0,2000\n2,6.25,28.5,0,3000\n3,-7,-9,0,4000\n4,-42,-13,0,5000\n"
    )
    out = tmp_path / "lux"
    args = ["import", "--photos", str(REAL / "*.jpg"), "--leds", str(leds), "--led-units", "in", "--scheme", "tone"]
    assert main([*args, "--out", str(out), "--row-time-s", "21.035e-6", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["frames"] == 2 and info["focal"] == "unknown" and info["device"] == "Lumia 1020"
    rec = read_recording(out)
    assert rec.readout_axis == "cols" and rec.exposure_s == 6e-05 and (rec.width, rec.height) == (4352, 7712)
    assert main([*args, "--out", str(out)]) == 1 and "--overwrite" in capsys.readouterr().err
    assert main(["decode", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert {t["id"] for t in doc["tracks"] if t["status"] == "ok"} == {1, 2, 3, 4}


def test_focal_length_fallbacks_in_order():
    """EXIF mm x FocalPlaneXResolution (per cm, of a larger original), then the device database at
    this resolution, then the 35 mm equivalent by the diagonal (warned), then unknown."""
    from occjax.importer.capture import Frames, _focal

    def frames(**exif):
        return Frames(None, None, 2000, 1500, None, False, "none", exif)

    notes = []
    f, how = _focal(frames(FocalLength=4.0, FocalPlaneXResolution=5000.0, FocalPlaneResolutionUnit=3,
                           PixelXDimension=4000), None, None, notes)  # fmt: skip
    assert f == pytest.approx(4.0 * 500.0 * 2000 / 4000) and "FocalPlaneXResolution" in how  # 500 px/mm
    f, how = _focal(frames(FocalLengthIn35mmFilm=28), "no such phone 9", None, notes)
    assert f == pytest.approx(28 / 43.267 * 2500.0) and "FocalLengthIn35mmFilm" in how
    assert any("not in the database" in n for n in notes) and any("35 mm equivalent" in n for n in notes)
    assert _focal(frames(), None, None, notes) == (None, "unknown")
    assert _focal(frames(FocalLength=4.0), None, 1234.0, notes) == (1234.0, "given")

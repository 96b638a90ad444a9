"""A phone capture (photos or a video, an LED map, optionally a sensor log) -> a recording.

Frames are copied byte for byte (never re-encoded). Frame times: a video's container timestamps
(OpenCV ``CAP_PROP_POS_MSEC`` of every frame), a photo's EXIF DateTimeOriginal +
SubSecTimeOriginal (+ OffsetTimeOriginal: then UTC), or file names in Unix milliseconds (Sensor
Logger's camera images and videos). They go to ``frame_times.csv`` (``frame,t_s`` from the first
frame). The sensor log is resampled at the frame times (gravity: linear; accelerometer: mean
over a window, a low-pass; quaternion: slerp; gyro: linear) and turned into the recording's
attitude convention (:mod:`occjax.importer.attitude`); the gyro, in camera axes, goes to
``gyro.csv``. Intrinsics: arguments first, then EXIF focal length (mm) with the device
database's pixel pitch (or the EXIF focal-plane resolution), then the database's focal length
at this resolution; what was used is written to ``meta.json["import"]``.
"""

from __future__ import annotations

import dataclasses
import os
import re
import warnings
from pathlib import Path

import numpy as np

from occjax.importer import attitude as A
from occjax.importer.exif import capture_time, image_size, read_exif
from occjax.importer.ledmap import read_led_map
from occjax.importer.sensorlog import read_sensor_log


class CaptureImportError(ValueError):
    """A capture that cannot be imported; the message names the file and the field."""


@dataclasses.dataclass
class Frames:
    files: list[Path] | None  # photos
    video: Path | None
    width: int
    height: int
    t: np.ndarray | None  # (F,) s in the frame clock
    absolute: bool  # t is Unix UTC seconds
    time_source: str
    exif: dict


def _photos(paths, photo_times: str, utc_offset_h: float | None) -> Frames:
    files = [Path(p) for p in paths]
    if not files:
        raise CaptureImportError("no photos given")
    for f in files:
        if not f.is_file():
            raise CaptureImportError(f"{f}: photo not found")
    sizes = [image_size(f) for f in files]
    for f, s in zip(files, sizes, strict=True):
        if s != sizes[0]:
            raise CaptureImportError(f"{f}: {s[0]}x{s[1]} differs from {files[0].name} ({sizes[0][0]}x{sizes[0][1]})")
    exifs = [read_exif(f) if f.suffix.lower() in (".jpg", ".jpeg") else {} for f in files]
    t, absolute, source = None, False, "none"
    if photo_times == "filename-ms":
        stems = [f.stem for f in files]
        bad = [s for s in stems if not re.fullmatch(r"\d{10,16}", s)]
        if bad:
            raise CaptureImportError(f"photo_times='filename-ms': {bad[0]!r} is not a Unix time in milliseconds")
        t, absolute, source = np.array([int(s) * 1e-3 for s in stems]), True, "file names (Unix ms)"
    elif photo_times == "exif":
        times = [capture_time(e) for e in exifs]
        if all(x[0] is not None for x in times):
            t = np.array([x[0] for x in times])
            absolute = all(x[1] for x in times)
            if not absolute and utc_offset_h is not None:
                t, absolute = t - 3600.0 * utc_offset_h, True
            sub = all(str(e.get("SubSecTimeOriginal") or "").strip().isdigit() for e in exifs)
            source = "EXIF DateTimeOriginal" + (" + SubSecTimeOriginal" if sub else " (1 s resolution)")
    elif photo_times != "none":
        raise CaptureImportError(f"photo_times must be 'exif', 'filename-ms' or 'none', got {photo_times!r}")
    if t is not None:
        order = np.argsort(t, kind="stable")
        if np.any(order != np.arange(len(t))):
            files, exifs, t = [files[k] for k in order], [exifs[k] for k in order], t[order]
    return Frames(files, None, sizes[0][0], sizes[0][1], t, absolute, source, exifs[0])


def _video(path, video_start: str) -> Frames:
    import cv2

    p = Path(path)
    if not p.is_file():
        raise CaptureImportError(f"{p}: video not found")
    cap = cv2.VideoCapture(str(p))
    if not cap.isOpened():
        raise CaptureImportError(f"{p}: OpenCV cannot open this video")
    w, h = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
    n_meta = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    t = []
    try:
        while cap.grab():
            t.append(cap.get(cv2.CAP_PROP_POS_MSEC) * 1e-3)
    finally:
        cap.release()
    if not t:
        raise CaptureImportError(f"{p}: no frame could be read")
    if len(t) != n_meta:
        warnings.warn(f"{p}: the container says {n_meta} frames, {len(t)} could be read", stacklevel=3)
    t = np.array(t)
    if np.any(np.diff(t) <= 0):
        raise CaptureImportError(f"{p}: frame timestamps (CAP_PROP_POS_MSEC) do not increase")
    absolute, source = False, "container timestamps (CAP_PROP_POS_MSEC)"
    if video_start == "filename-ms":
        if not re.fullmatch(r"\d{10,16}", p.stem):
            raise CaptureImportError(f"video_start='filename-ms': {p.name!r} is not named by a Unix time in ms")
        t, absolute, source = t + int(p.stem) * 1e-3, True, source + " + file name (Unix ms)"
    elif video_start != "relative":
        raise CaptureImportError(f"video_start must be 'relative' or 'filename-ms', got {video_start!r}")
    return Frames(None, p, w, h, t, absolute, source, {})


def _focal(frames: Frames, model, focal_px, notes):
    """(focal_px or None, how)."""
    if focal_px is not None:
        return float(focal_px), "given"
    from occjax.calibrate.devices import DeviceNotFound, device_intrinsics, find_device

    e, w, h = frames.exif, frames.width, frames.height
    f_mm = e.get("FocalLength")
    dev = None
    if model:
        try:
            dev = find_device(model)
        except DeviceNotFound as exc:
            notes.append(f"device {model!r} not in the database: {exc}")
    if f_mm and dev is not None:
        W0, H0 = dev["native_resolution"]
        pitch_mm = dev["pixel_pitch_um"]["value"] * 1e-3
        f = f_mm / pitch_mm * max(w, h) / max(W0, H0)
        return (
            f,
            f"EXIF FocalLength {f_mm:g} mm / pixel pitch {pitch_mm * 1e3:g} um ({dev['model']}), scaled to {max(w, h)} px",
        )
    res, unit = e.get("FocalPlaneXResolution"), e.get("FocalPlaneResolutionUnit")
    if f_mm and res and unit in (2, 3, 4):
        per_mm = res / {2: 25.4, 3: 10.0, 4: 1.0}[unit]
        px_w = e.get("PixelXDimension") or w
        return f_mm * per_mm * w / px_w, f"EXIF FocalLength {f_mm:g} mm x FocalPlaneXResolution"
    if dev is not None:
        d = device_intrinsics(dev["model"], (w, h))
        return float(d["focal_px"]), f"device database {dev['model']} at {w}x{h}: {d['source']['focal_px']}"
    f35 = e.get("FocalLengthIn35mmFilm")
    if f35:
        f = f35 / 43.267 * float(np.hypot(w, h))  # 35 mm equivalent by the diagonal (CIPA DC-008)
        notes.append("focal length from the 35 mm equivalent (approximate, a few %): calibrate the phone")
        return f, f"EXIF FocalLengthIn35mmFilm {f35} mm x diagonal / 43.27 mm"
    notes.append("focal length unknown: occjax locate estimates it per frame (calibrate the phone for better)")
    return None, "unknown"


def _attitude(log, t_frames, R_dc, *, accel_window_s, max_gap_s, map_heading_deg, notes):
    """roll, pitch, yaw (or None), ok mask, gyro in camera axes (or None) at the frame times."""
    F = len(t_frames)
    up, ok_up = None, np.zeros(F, bool)
    if log.up is not None:
        s = log.up
        if s.kind == "gravity":
            up, ok_up = A.interpolate(s.t, s.v, t_frames, max_gap_s)
        else:
            up, ok_up = A.window_mean(s.t, s.v, t_frames, accel_window_s / 2)
    R_wd, ok_q = None, np.zeros(F, bool)
    if log.quat is not None:
        q, ok_q = A.slerp(log.quat.t, log.quat.v, t_frames, max_gap_s)
        R = A.quat_to_matrix(q)
        if up is not None and np.any(ok_q & ok_up):
            both = ok_q & ok_up
            u = up[both] / np.linalg.norm(up[both], axis=1, keepdims=True)
            agree = {
                d: float(np.mean(np.sum(Rc[both][:, 2, :] * u, axis=1)))
                for d, Rc in (("d2w", R), ("w2d", np.swapaxes(R, 1, 2)))
            }
            best = max(agree, key=agree.get)
            if agree[best] < 0.95:
                notes.append(
                    f"the orientation quaternions disagree with gravity (mean cos {agree[best]:.2f}): not used"
                )
                R, ok_q = None, np.zeros(F, bool)
            elif best == "w2d":
                notes.append("the log's quaternions map world to device (checked against its gravity): inverted")
                R = np.swapaxes(R, 1, 2)
        elif up is None:
            notes.append("attitude from quaternions taken as device-to-world (no gravity in the log to check it)")
        R_wd = R
    if up is None and R_wd is None:
        raise CaptureImportError("the sensor log has neither gravity/acceleration nor an orientation quaternion")
    if up is not None:
        up_cam = up @ R_dc  # rows: up in camera coordinates (R_dc^T up)
        roll, pitch = A.roll_pitch_from_up(up_cam)
        ok = ok_up
    else:
        R_wc = R_wd @ R_dc
        roll, pitch, _ = A.euler_from_R_wc(R_wc)
        ok = ok_q
    yaw = None
    if map_heading_deg is not None:
        if R_wd is None:
            raise CaptureImportError("map_heading_deg needs orientation quaternions in the sensor log")
        alpha = np.radians(90.0 - map_heading_deg)  # the map's +x axis, counter-clockwise from east
        _, _, yaw = A.euler_from_R_wc(A.rz(-alpha)[None] @ R_wd @ R_dc)
        ok = ok & ok_q
    gyro = None
    if log.gyro is not None:
        g, ok_g = A.interpolate(log.gyro.t, log.gyro.v, t_frames, max_gap_s)
        gyro = (g @ R_dc, ok_g)
    return roll, pitch, yaw, ok, gyro


def import_capture(
    out: str | os.PathLike,
    *,
    leds: str | os.PathLike,
    photos=None,
    video: str | os.PathLike | None = None,
    scheme: str = "2fsook",
    modulation: dict | None = None,
    led_units: str = "m",
    sensors: str | os.PathLike | None = None,
    sensor_format: str = "auto",
    standardised: bool = False,
    sensor_time_offset_s: float | None = None,
    photo_times: str = "exif",
    video_start: str = "relative",
    utc_offset_h: float | None = None,
    device: str | None = None,
    focal_px: float | None = None,
    cx: float | None = None,
    cy: float | None = None,
    row_time_s: float | None = None,
    exposure_s: float | None = None,
    camera_axes: str | None = None,
    map_heading_deg: float | None = None,
    accel_window_s: float = 0.2,
    max_gap_s: float = 0.25,
    overwrite: bool = False,
) -> tuple[Path, dict]:
    """Make a recording at ``out`` from photos (list of paths) or a video; returns (path, report).

    The report says what was taken from where (times, focal length, read-out axis, the sensor
    log and its alignment) and lists warnings (also in ``meta.json["import"]``)."""
    from occjax.io import write_recording

    if (photos is None) == (video is None):
        raise CaptureImportError("give photos or a video (one of them)")
    if scheme not in ("2fsook", "tone"):
        raise CaptureImportError(f"scheme must be '2fsook' or 'tone', got {scheme!r}")
    if focal_px is not None and not (np.isfinite(float(focal_px)) and float(focal_px) > 0):
        raise CaptureImportError(f"--focal-px: must be a finite focal length > 0 px, got {focal_px!r}")
    notes: list[str] = []
    fr = _photos(photos, photo_times, utc_offset_h) if photos is not None else _video(video, video_start)
    led_list = read_led_map(leds, units=led_units, scheme=scheme)
    model = device or fr.exif.get("Model")
    f, f_how = _focal(fr, model, focal_px, notes)
    if row_time_s is None and model:
        from occjax.calibrate.devices import DeviceNotFound, device_intrinsics

        try:
            row_time_s = device_intrinsics(model, (fr.width, fr.height)).get("row_time_s")
        except DeviceNotFound:
            pass
    if row_time_s is None:
        notes.append("row_time_s unknown: occjax decode estimates it (occjax calibrate --row-time measures it)")
    exposure = exposure_s if exposure_s is not None else fr.exif.get("ExposureTime")
    if camera_axes:
        R_dc = A.parse_axes(camera_axes)
        native_y = np.array([-1.0, 0.0, 0.0])  # the sensor's lines advance along -x_dev (module docstring)
        readout = "rows" if abs(R_dc[:, 1] @ native_y) > 0.5 else "cols"
        axes_how = f"given ({camera_axes})"
    else:
        R_dc, readout, axes_how = A.camera_axes(fr.width, fr.height, fr.exif.get("Orientation"))
    cam = {"width": fr.width, "height": fr.height}
    if f is not None:
        cam.update(fx=f, fy=f)
    if cx is not None:
        cam["cx"] = float(cx)
    if cy is not None:
        cam["cy"] = float(cy)
    meta = {
        "camera": cam,
        "readout_axis": readout,
        "modulation": {"scheme": scheme, **(modulation or {})},
        "leds": led_list,
    }
    if row_time_s is not None:
        meta["row_time_s"] = float(row_time_s)
    if exposure:
        meta["exposure_s"] = float(exposure)
    n = len(fr.files) if fr.files is not None else len(fr.t)
    extra = {}
    if fr.t is not None:
        t_rel = fr.t - fr.t[0]
        extra["frame_times.csv"] = "frame,t_s\n" + "".join(f"{k},{v!r}\n" for k, v in enumerate(t_rel.tolist()))
        if fr.video is not None and n > 1:
            meta["fps"] = float(1.0 / np.median(np.diff(fr.t)))
    info = {
        "source": str(fr.video or fr.files[0].parent),
        "frames": n,
        "frame_times": fr.time_source,
        "device": model,
        "focal": f_how,
        "readout_axis": axes_how,
        "camera_axes_in_device": R_dc.T.round(6).tolist(),
    }
    imu = None
    if sensors is not None:
        if fr.t is None:
            raise CaptureImportError("a sensor log needs frame times (EXIF times, file names or a video)")
        log = read_sensor_log(sensors, sensor_format, standardised=standardised)
        notes.extend(log.notes)
        if sensor_time_offset_s is not None:
            offset, how = float(sensor_time_offset_s), "given"
        elif fr.absolute and log.absolute:
            offset, how = 0.0, "both clocks are UTC"
        else:
            offset, how = log.span()[0] - fr.t[0], "assumed: the log starts with the first frame"
            notes.append(
                "frame and sensor clocks are not both absolute: the log is assumed to start with the first frame; give sensor_time_offset_s"
            )
        t_log = fr.t + offset
        roll, pitch, yaw, ok, gyro = _attitude(
            log,
            t_log,
            R_dc,
            accel_window_s=accel_window_s,
            max_gap_s=max_gap_s,
            map_heading_deg=map_heading_deg,
            notes=notes,
        )
        if not ok.any():
            lo, hi = log.span()
            raise CaptureImportError(
                f"{sensors}: the sensor log ({lo:.3f}..{hi:.3f} s) covers none of the frame times "
                f"({t_log[0]:.3f}..{t_log[-1]:.3f} s on its clock; offset {offset:g} s, {how})"
            )
        if not ok.all():
            notes.append(f"{int((~ok).sum())} of {n} frames have no sensor sample nearby: no imu.csv row for them")
        k = np.nonzero(ok)[0]
        imu = {"frame": k, "t_s": fr.t[k] - fr.t[0], "roll_rad": roll[k], "pitch_rad": pitch[k]}
        if yaw is not None:
            imu["yaw_rad"] = yaw[k]
        if gyro is not None:
            g, ok_g = gyro
            kg = np.nonzero(ok_g)[0]
            rows = "".join(
                f"{j},{float(fr.t[j] - fr.t[0])!r},{float(g[j, 0])!r},{float(g[j, 1])!r},{float(g[j, 2])!r}\n"
                for j in kg
            )
            extra["gyro.csv"] = "frame,t_s,wx_rad_s,wy_rad_s,wz_rad_s\n" + rows
        info["sensor_log"] = {
            "path": str(sensors),
            "format": log.format,
            "platform": log.platform,
            "offset_s": offset,
            "alignment": how,
            "attitude_from": "gravity" if log.up is not None else "quaternion",
            "frames_with_attitude": int(ok.sum()),
        }
    info["warnings"] = notes
    meta["import"] = info
    kw = {"frame_files": fr.files} if fr.files is not None else {"video": fr.video}
    path = write_recording(out, meta, imu=imu, extra_files=extra, overwrite=overwrite, **kw)
    return path, info

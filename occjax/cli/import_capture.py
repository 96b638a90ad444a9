"""``occjax import``: a phone capture (photos or a video + LED map + sensor log) -> a recording."""

from __future__ import annotations

import glob
import json


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "import",
        help="make a recording from phone photos or a video, an LED map CSV and a sensor log",
        description="Copy the frames (never re-encoded), take frame times from EXIF or the video container, the "
        "focal length from EXIF + the device database, the read-out axis from how the image is stored, and the "
        "camera attitude from a phone sensor log (Sensor Logger, phyphox, Android GnssLogger, iOS SensorLog, or "
        "a generic CSV) resampled to the frame times. Formats and conventions: docs/import.md.",
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--photos", nargs="+", metavar="JPG", help="photo files or glob patterns (quote them)")
    src.add_argument("--video", help="one video file (frame times from its container)")
    p.add_argument("--leds", required=True, help="LED map CSV: id,x,y,z[,diameter][,tone_hz]")
    p.add_argument("--out", required=True, help="recording folder to create")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out folder")
    p.add_argument("--led-units", default="m", choices=("m", "cm", "mm", "in", "ft"), help="units of the LED map")
    p.add_argument("--scheme", default="2fsook", choices=("2fsook", "tone"), help="LED modulation (default 2fsook)")
    p.add_argument("--f0-hz", type=float, help="2FSOOK subcarrier of symbol 0 (default 2000)")
    p.add_argument("--f1-hz", type=float, help="2FSOOK subcarrier of symbol 1 (default 4000)")
    p.add_argument("--symbol-rate-hz", type=float, help="2FSOOK symbols per second (default 20)")
    p.add_argument("--id-bits", type=int, help="2FSOOK ID bits (default 5)")
    p.add_argument("--framing", choices=("paper", "robust"), help="2FSOOK packet framing (default paper)")
    p.add_argument("--sensors", help="phone sensor log: a file, folder or zip")
    p.add_argument(
        "--sensor-format",
        default="auto",
        choices=("auto", "sensorlogger", "phyphox", "gnsslogger", "sensorlog", "generic"),
        help="format of --sensors (default: detected)",
    )
    p.add_argument(
        "--standardised", action="store_true", help="Sensor Logger on iOS with 'Standardise Units & Frames' on"
    )
    p.add_argument(
        "--sensor-time-offset-s",
        type=float,
        help="sensor-log time minus frame time (s); default 0 when both clocks are UTC, else the log is assumed "
        "to start with the first frame",
    )
    p.add_argument(
        "--photo-times",
        default="exif",
        choices=("exif", "filename-ms", "none"),
        help="photo times from EXIF (default), from file names in Unix ms (Sensor Logger's camera), or none",
    )
    p.add_argument(
        "--video-start",
        default="relative",
        choices=("relative", "filename-ms"),
        help="the video's first frame time: unknown (relative) or its file name in Unix ms (Sensor Logger)",
    )
    p.add_argument("--utc-offset-h", type=float, help="time zone of EXIF times without an offset tag (hours)")
    p.add_argument("--device", help="device model for the database (default: EXIF Model)")
    p.add_argument("--focal-px", type=float, help="focal length (px), e.g. from occjax calibrate")
    p.add_argument("--cx", type=float, help="principal point x (px; default image centre)")
    p.add_argument("--cy", type=float, help="principal point y (px; default image centre)")
    p.add_argument("--row-time-s", type=float, help="rolling-shutter line time (s; default: database or estimated)")
    p.add_argument("--exposure-s", type=float, help="exposure time (s; default EXIF ExposureTime)")
    p.add_argument(
        "--camera-axes",
        help="the stored image's x,y axes in device axes, e.g. '-y,-x' (default from how the image is stored)",
    )
    p.add_argument(
        "--map-heading-deg", type=float, help="compass bearing of the LED map's +x axis (deg): also write the yaw"
    )
    p.add_argument(
        "--accel-window-s", type=float, default=0.2, help="accelerometer low-pass window around each frame (s)"
    )
    p.add_argument(
        "--max-gap-s", type=float, default=0.25, help="largest gap between sensor samples to interpolate (s)"
    )
    p.add_argument("--json", action="store_true", help="print the import report as JSON")
    p.set_defaults(func=run)


def _expand(patterns) -> list[str]:
    out = []
    for pat in patterns:
        hits = sorted(glob.glob(pat))
        if not hits and not any(c in pat for c in "*?["):
            hits = [pat]  # a plain name: let the importer say it is missing
        if not hits:
            raise FileNotFoundError(f"no file matches {pat!r}")
        out.extend(hits)
    return out


def run(args) -> int:
    from occjax.cli import refuse_existing
    from occjax.importer import import_capture

    refuse_existing(args.out, args.overwrite)
    mod = {
        k: getattr(args, a)
        for k, a in (
            ("f0_hz", "f0_hz"),
            ("f1_hz", "f1_hz"),
            ("symbol_rate_hz", "symbol_rate_hz"),
            ("id_bits", "id_bits"),
            ("framing", "framing"),
        )
        if getattr(args, a) is not None
    }
    path, info = import_capture(
        args.out,
        leds=args.leds,
        photos=_expand(args.photos) if args.photos else None,
        video=args.video,
        scheme=args.scheme,
        modulation=mod,
        led_units=args.led_units,
        sensors=args.sensors,
        sensor_format=args.sensor_format,
        standardised=args.standardised,
        sensor_time_offset_s=args.sensor_time_offset_s,
        photo_times=args.photo_times,
        video_start=args.video_start,
        utc_offset_h=args.utc_offset_h,
        device=args.device,
        focal_px=args.focal_px,
        cx=args.cx,
        cy=args.cy,
        row_time_s=args.row_time_s,
        exposure_s=args.exposure_s,
        camera_axes=args.camera_axes,
        map_heading_deg=args.map_heading_deg,
        accel_window_s=args.accel_window_s,
        max_gap_s=args.max_gap_s,
        overwrite=args.overwrite,
    )
    if args.json:
        print(json.dumps({"recording": str(path), **info}))
        return 0
    print(f"wrote {path}: {info['frames']} frames ({info['frame_times']}); focal: {info['focal']}")
    print(f"  read-out: {info['readout_axis']}")
    s = info.get("sensor_log")
    if s:
        print(
            f"  attitude from {s['format']} ({s['attitude_from']}) for {s['frames_with_attitude']} frames; "
            f"clock offset {s['offset_s']:g} s ({s['alignment']})"
        )
    for w in info["warnings"]:
        print(f"  warning: {w}")
    return 0

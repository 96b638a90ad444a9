"""``occjax calibrate``: focal length (LED bundle) or read-out time of a camera from recordings."""

from __future__ import annotations

import json
import sys
from pathlib import Path


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "calibrate",
        help="calibrate focal length / principal point (LED captures) or row read-out time",
        description="Focal length from recordings of a known LED map held still at several tilted poses "
        "(decoded with occjax.decode, split into static segments, bundle-adjusted with shared intrinsics), "
        "or, with --row-time, the rolling-shutter line time from any banded capture (a whole-sensor flicker frame "
        "through a diffuser, LED discs, several tones at once) of LEDs blinking at --known-hz or the LED map's "
        "tones, checked for consistency and against the recording's own row_time_s. Prints the "
        "estimate with 1-sigma and writes an occjax-calibration/1 file with --out (merged into it if it exists).",
    )
    p.add_argument(
        "recordings",
        nargs="*",
        metavar="REC",
        help="recording directories (--row-time: one recording, or one image or video file)",
    )
    p.add_argument("--out", default=None, help="write/merge the occjax-calibration/1 JSON file")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--row-time", action="store_true", help="calibrate the row read-out time instead")
    p.add_argument(
        "--known-hz",
        type=float,
        default=None,
        help="LED blink frequency for --row-time (Hz); optional for a tone recording (its LED map's tones are "
        "matched to the bands by their ratios)",
    )
    p.add_argument(
        "--readout-axis",
        choices=("rows", "cols"),
        default=None,
        help="--row-time: image axis along which read-out advances (default: the recording's, or rows for an "
        "image/video file)",
    )
    p.add_argument(
        "--max-frames", type=int, default=None, help="--row-time: use at most this many frames (default: all)"
    )
    p.add_argument(
        "--known-hz-sigma-rel",
        type=float,
        default=0.0,
        help="relative 1-sigma of the LED frequency (clock tolerance), added to the row-time sigma",
    )
    p.add_argument(
        "--plan",
        type=float,
        default=None,
        metavar="REL",
        help="print a capture plan for a target sigma_f/f (e.g. 0.005) and exit",
    )
    p.add_argument("--points", default=None, help="CSV frame,id,u_px,v_px[,sigma_px] instead of decoding (one REC)")
    p.add_argument("--fit-principal-point", action="store_true", help="also estimate cx, cy")
    p.add_argument("--device", default=None, help="device model for the initial focal length (database lookup)")
    p.add_argument(
        "--f-init",
        type=float,
        default=None,
        help="initial focal length (px); default: --device, else the recordings' camera.fx, else from homographies",
    )
    p.add_argument("--loss", default="huber", choices=("linear", "huber", "cauchy"), help="robust loss")
    p.add_argument("--no-segments", action="store_true", help="treat every frame as its own pose")
    p.add_argument("--min-frames", type=int, default=3, help="shortest static segment (frames)")
    p.add_argument("--max-sigma-rel", type=float, default=0.02, help="refuse if CRLB sigma_f/f exceeds this")
    p.add_argument("--sigma-px", type=float, default=None, help="LED-centre sigma (px) if not estimated")
    p.add_argument("--no-progress", action="store_true", help="no progress lines on stderr")
    p.set_defaults(func=run)


def _emit(args, d, text):
    print(json.dumps(d) if args.json else text)


def _write(args, cal):
    from occjax.calibrate.result import load_calibration, merge_calibrations, write_calibration

    if not args.out:
        return
    out = Path(args.out)
    if out.exists():
        old = load_calibration(out)
        if old["resolution"] == cal["resolution"]:
            cal = merge_calibrations(old, cal)
    write_calibration(out, cal)
    if not args.json:
        print(f"wrote {out}")


class _RowTimeSource:
    """Frames and camera facts for --row-time: a recording directory, or one image / video file
    (read in storage order, EXIF orientation ignored: there rows are usually the read-out lines)."""

    def __init__(self, path: str, readout_axis: str | None, max_frames: int | None):
        import cv2

        from occjax.io import read_recording

        p = Path(path)
        self.name, self.max_frames = str(p), max_frames
        self.recorded_row_time_s = self.exposure_s = None
        self.tones_hz: list[float] = []
        if p.is_dir():
            rec = read_recording(p)
            self._rec, self.width, self.height = rec, rec.width, rec.height
            self.readout_axis = readout_axis or rec.readout_axis
            self.recorded_row_time_s, self.exposure_s = rec.row_time_s, rec.exposure_s
            if rec.scheme == "tone":
                self.tones_hz = sorted({float(d["tone_hz"]) for d in rec.leds})
            self.n_frames = rec.n_frames
            return
        if not p.is_file():
            raise FileNotFoundError(f"{p}: no such recording, image or video")
        self._rec = None
        self.readout_axis = readout_axis or "rows"
        img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        if img is not None:
            self._frames = [img]
        else:
            cap = cv2.VideoCapture(str(p))
            if not cap.isOpened():
                raise ValueError(f"{p}: OpenCV reads it neither as an image nor as a video")
            self._cap = cap
            self._frames = None
            ok, img = cap.read()
            if not ok:
                raise ValueError(f"{p}: the video has no readable frame")
            self._first = img
        self.height, self.width = img.shape[:2]
        self.n_frames = 1 if self._frames is not None else int(self._cap.get(cv2.CAP_PROP_FRAME_COUNT))

    def frames(self):
        """(index, image) pairs, at most max_frames."""
        limit = self.max_frames or (1 << 62)
        if self._rec is not None:
            for k, item in enumerate(self._rec.iter_frames()):
                if k >= limit:
                    return
                yield item
        elif self._frames is not None:
            yield 0, self._frames[0]
        else:
            k, img = 0, self._first
            while img is not None and k < limit:
                yield k, img
                ok, img = self._cap.read()
                img = img if ok else None
                k += 1


def run_row_time(args) -> int:
    from occjax.calibrate.result import make_calibration
    from occjax.calibrate.rowtime import calibrate_row_time
    from occjax.cli._progress import Progress

    if len(args.recordings) != 1:
        raise ValueError("--row-time takes exactly one recording, image or video")
    if args.max_frames is not None and args.max_frames < 1:
        raise ValueError(f"--max-frames must be >= 1, got {args.max_frames}")
    if not (args.known_hz_sigma_rel >= 0):
        raise ValueError(f"--known-hz-sigma-rel must be >= 0, got {args.known_hz_sigma_rel}")
    src = _RowTimeSource(args.recordings[0], args.readout_axis, args.max_frames)
    if args.known_hz is None and not src.tones_hz:
        raise ValueError(
            "--row-time needs --known-hz F (the LED's blink frequency), unless the recording is a tone "
            "recording whose LED map gives the tones"
        )
    prog = Progress(not getattr(args, "no_progress", False))
    n = min(src.n_frames, args.max_frames or src.n_frames)
    prog.stage(f"measuring bands in {n} frame(s) of {src.name}", f"measured {src.name}")
    r = calibrate_row_time(
        src.frames(),
        args.known_hz,
        tones_hz=src.tones_hz or None,
        readout_axis=src.readout_axis,
        recorded_row_time_s=src.recorded_row_time_s,
        exposure_s=src.exposure_s,
        known_hz_rel_sigma=args.known_hz_sigma_rel,
    )
    prog.done()
    tones = [p["tone_hz"] for p in r.per_tone]
    d = dict(
        r.summary(),
        known_hz=args.known_hz,
        tones_hz=tones,
        resolution=[src.width, src.height],
        readout_axis=src.readout_axis,
        source=src.name,
    )
    rel = r.sigma_row_time_s / r.row_time_s
    kinds = sorted({k for p in r.per_tone for k in p["kinds"]})
    lines = [
        f"row_time_s = {r.row_time_s * 1e6:.5f} +- {r.sigma_row_time_s * 1e6:.5f} us ({100 * rel:.2g}%, 1 sigma) "
        f"from {r.frames_used} frames ({', '.join(kinds)}) at {', '.join(f'{f:g}' for f in tones)} Hz; "
        f"status {r.status}; rejected frames {r.rejected_frames}, no bands in {len(r.skipped_frames)} frames"
    ]
    for p in r.per_tone:
        lines.append(
            f"  {p['tone_hz']:g} Hz: {p['row_time_s'] * 1e6:.5f} +- {p['sigma_s'] * 1e6:.5f} us from {p['bands']} "
            f"band(s) in {p['frames_used']} frame(s), chi2/dof {p['chi2_per_dof']:.3g}"
        )
    if len(r.per_tone) > 1:
        lines.append(f"  tones agree: chi2/dof {r.tones_chi2_per_dof:.3g}, p = {r.tones_p_value:.3g}")
    for w in r.warnings:
        print(f"warning: {w}", file=sys.stderr)
    _emit(args, d, "\n".join(lines))
    hz = f" --known-hz {args.known_hz:g}" if args.known_hz is not None else ""
    cal = make_calibration(
        (src.width, src.height),
        row_time_s=r.row_time_s,
        sigma_row_time_s=r.sigma_row_time_s,
        frames_used=r.frames_used,
        readout_axis=src.readout_axis,
        source=f"occjax calibrate --row-time {src.name}{hz}",
        details={k: d[k] for k in ("status", "warnings", "per_tone", "tones_hz")},
    )
    _write(args, cal)
    return 0


def run_plan(args) -> int:
    from occjax.calibrate.identifiability import plan

    p = plan(args.plan)
    if args.json:
        print(json.dumps(p))
        return 0
    print(
        f"capture plan for sigma_f/f <= {100 * args.plan:.2g}% (LED grid 0.5 m pitch, 2-2.5 m away, 0.3 px "
        "centres, f 650 px; expected CRLB over random poses):"
    )
    print("  LEDs  tilt(deg)  " + "  ".join(f"{n:>4d} poses" for n in sorted({r["n_poses"] for r in p["table"]})))
    keys = sorted({(r["n_leds"], r["tilt_deg"]) for r in p["table"]})
    for nl, t in keys:
        cells = [r for r in p["table"] if r["n_leds"] == nl and r["tilt_deg"] == t]
        cells.sort(key=lambda r: r["n_poses"])
        print(f"  {nl:4d}  {t:9.0f}  " + "  ".join(f"{100 * r['rel_sigma_f']:9.3g}%" for r in cells))
    rec = p["recommendation"]
    print(
        "recommendation: "
        + (
            f"{rec['n_poses']} poses tilted up to {rec['tilt_deg']:.0f} deg with {rec['n_leds']} "
            f"LEDs in view (expected {100 * rec['rel_sigma_f']:.2g}%)"
            if rec
            else "none in the table"
        )
    )
    return 0


def run(args) -> int:
    if args.plan is not None:
        return run_plan(args)
    if args.row_time:
        return run_row_time(args)
    from occjax.calibrate.errors import CalibrationError
    from occjax.calibrate.recordings import calibrate_recordings
    from occjax.calibrate.result import make_calibration
    from occjax.cli._progress import Progress

    if not args.recordings:
        raise ValueError("give one or more recordings (REC...)")
    if args.points and len(args.recordings) != 1:
        raise ValueError("--points goes with exactly one recording")

    def tell(run):
        for note in run.notes:
            print(f"warning: {note}", file=sys.stderr)
        if run.f_init is not None:
            print(
                f"initial focal length {run.f_init:.1f} px ({run.f_init_source}); the estimate is from the data",
                file=sys.stderr,
            )

    try:
        run = calibrate_recordings(
            args.recordings,
            points=args.points,
            fit_principal_point=args.fit_principal_point,
            f_init=args.f_init,
            device=args.device,
            loss=args.loss,
            segments=not args.no_segments,
            min_frames=args.min_frames,
            max_rel_sigma_f=args.max_sigma_rel,
            sigma_px=args.sigma_px,
            progress=Progress(not args.no_progress),
        )
    except CalibrationError as exc:
        tell(exc.run)
        if args.json:
            print(json.dumps({"error": str(exc), "poses": len(exc.run.arrays.poses)}))
        raise
    tell(run)
    r, arr = run.result, run.arrays
    w, h = arr.resolution
    b = r.bound
    d = dict(
        r.summary(),
        poses=len(arr.poses),
        frames_total=arr.n_frames_total,
        resolution=[w, h],
        rel_sigma_focal=r.sigma_focal_px / r.focal_px,
        crlb_sigma_focal_px=b.sigma_focal_px,
        sigma_detection_px=arr.sigma_detection_px,
        outlier_poses=[arr.poses[i] for i in r.outlier_frames],
    )
    pp = (
        f"cx = {r.cx:.2f} +- {r.sigma_cx:.2f}, cy = {r.cy:.2f} +- {r.sigma_cy:.2f} px"
        if r.fit_principal_point
        else f"cx, cy = {r.cx:.2f}, {r.cy:.2f} px (fixed)"
    )
    text = (
        f"focal_px = {r.focal_px:.2f} +- {r.sigma_focal_px:.2f} px ({100 * r.sigma_focal_px / r.focal_px:.2g}%, "
        f"1 sigma); {pp}\n  {len(r.frames_used)} of {len(arr.poses)} static poses used ({arr.n_frames_total} "
        f"frames); outlier poses {r.outlier_frames}, outlier points {len(r.outlier_points)}; chi2/dof "
        f"{r.chi2 / r.dof:.3g}; max |corr(f, depth)| {b.max_abs_corr_f_depth:.3f}"
    )
    if r.chi2_scale > 3:
        print(f"warning: poor fit (chi2/dof {r.chi2 / r.dof:.3g}): wrong LED map or decodes?", file=sys.stderr)
    _emit(args, d, text)
    cal = make_calibration(
        (w, h),
        focal_px=r.focal_px,
        sigma_focal_px=r.sigma_focal_px,
        cx=r.cx,
        cy=r.cy,
        sigma_cx=r.sigma_cx,
        sigma_cy=r.sigma_cy,
        frames_used=len(r.frames_used),
        source="occjax calibrate (LED bundle) " + " ".join(str(p) for p in args.recordings),
        details=dict(
            poses=arr.poses,
            outlier_poses=r.outlier_frames,
            chi2=r.chi2,
            dof=r.dof,
            fit_principal_point=r.fit_principal_point,
            loss=args.loss,
        ),
    )
    _write(args, cal)
    return 0

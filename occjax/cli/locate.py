"""``occjax locate REC``: decode every frame and solve the camera position per frame."""

from __future__ import annotations

import sys


def register(sub):
    p = sub.add_parser("locate", help="decode + solve position per frame", description=__doc__)
    p.add_argument("recording")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.add_argument("--method", choices=("joint", "paper"), default="joint")
    p.add_argument(
        "--paper-variant",
        choices=("paper", "derived", "rectified"),
        default="paper",
        help="paper method: eq. 6-15 as printed, with sign/foreshortening fixes, or tilt-rectified (docs/ranging-derivation.md)",
    )
    p.add_argument(
        "--weights",
        choices=("none", "emcee"),
        default="none",
        help="paper method: eq. 19 weights from an emcee posterior per frame",
    )
    p.add_argument("--focal-px", type=float, default=None, help="known focal length in pixels")
    p.add_argument("--calibration", default=None, help="occjax-calibration/1 file (from occjax calibrate)")
    p.add_argument("--estimate-focal", action="store_true", help="estimate focal per frame even if camera.fx is known")
    p.add_argument("--shared-focal", action="store_true", help="one focal length for the whole recording (bundle)")
    p.add_argument("--pixel-sigma", type=float, default=None, help="LED-centre noise (px) for the covariance")
    p.add_argument("--max-frames", type=int, default=None)
    p.set_defaults(func=run)


def format_table(res) -> str:
    """One line per frame (position, sigma, error, reprojection RMS, model-check p-value, LEDs);
    under a frame whose status has a reason (repaired, inconsistent, ...), the reason."""
    lines = [
        f"{'frame':>5} {'status':<13} {'x_m':>8} {'y_m':>8} {'z_m':>8} {'f_px':>8} {'sigma_xyz_cm':>18} {'err_cm':>7}"
        f" {'rms_px':>7} {'p':>7}  leds"
    ]
    for f in res.frames:
        rms = f"{f['rms_px']:7.2f}" if f.get("rms_px") is not None else f"{'-':>7}"
        pv = f.get("p_value")
        p = f"{'-':>7}" if pv is None else (f"{pv:7.3f}" if pv >= 1e-3 else f"{pv:7.0e}")
        if f["position_m"]:
            x, y, z = f["position_m"]
            s = " ".join(f"{v * 100:5.1f}" for v in f["sigma_m"]) if f["sigma_m"] else "-"
            e = f"{f['error_m'] * 100:7.2f}" if f["error_m"] is not None else "      -"
            lines.append(
                f"{f['index']:>5} {f['status']:<13} {x:8.3f} {y:8.3f} {z:8.3f} {f['focal_px']:8.1f} {s:>18} {e} {rms} {p}"
                f"  {f['leds']}"
            )
        else:
            lines.append(f"{f['index']:>5} {f['status'][:40]:<13} {'':>59} {rms} {p}  {f['leds']}")
        if f.get("status_reason"):
            lines.append(f"{'':>6}{f['status_reason']}")
    return "\n".join(lines)


def format_summary(res) -> str:
    s = res.summary()
    out = [
        f"method {s['method']}: {s['n_ok']}/{s['n_frames']} frames located "
        f"(focal: {s['intrinsics']['source']}); decode {s['timing']['decode_s']:.2f} s, solve {s['timing']['solve_s']:.2f} s"
    ]
    e = s["error_m"]
    if e:
        out.append(
            f"position error vs truth: median {e['median'] * 100:.2f} cm, mean {e['mean'] * 100:.2f} cm, 95th {e['p95'] * 100:.2f} cm (n={e['n']})"
        )
    for w in s["warnings"]:
        out.append(f"warning: {w}")
    return "\n".join(out)


def run(args) -> int:
    from occjax.io import read_recording
    from occjax.locate import DEFAULT_PIXEL_SIGMA, locate_recording

    rec = read_recording(args.recording)
    res = locate_recording(
        rec,
        method=args.method,
        focal_px=args.focal_px,
        calibration=args.calibration,
        estimate_focal=args.estimate_focal,
        shared_focal=args.shared_focal,
        paper_variant=args.paper_variant,
        weights=args.weights,
        pixel_sigma=args.pixel_sigma or DEFAULT_PIXEL_SIGMA,
        max_frames=args.max_frames,
    )
    if args.json:
        sys.stdout.write(res.to_json(indent=1) + "\n")
    else:
        print(format_table(res))
        print(format_summary(res))
    return 0

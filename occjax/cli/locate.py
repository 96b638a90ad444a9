"""``occjax locate REC``: decode every frame and solve the camera position per frame."""

from __future__ import annotations

import sys

FORMAT = "occjax-locate/1"  # the --json document: {"format", "frames", "summary"}


def register(sub):
    from occjax.locate_settings import add_arguments

    p = sub.add_parser(
        "locate",
        help="decode + solve position per frame",
        description="Decode every frame of a recording (occjax decode), then solve each frame's camera position "
        "(and focal length unless it is known) from the decoded LEDs and the LED map. Prints a table and a summary "
        f"or, with --json, one {FORMAT} document; progress (decoding, compiling, solving) goes to stderr. "
        "Exit status 3 when no frame was located (the reason is printed).",
    )
    p.add_argument("recording", help="recording directory (meta.json + frames; see docs/recording-format.md)")
    p.add_argument("--json", action="store_true", help=f"print one {FORMAT} JSON document")
    add_arguments(p)  # the LocateSettings fields: --method, --focal-px, --pixel-sigma, ... (checked on entry)
    p.add_argument("--no-progress", action="store_true", help="no progress lines on stderr")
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
    n_unv = s["status_counts"].get("unverified", 0)
    if n_unv:
        out.append(f"{n_unv} more frame(s) unverified: a position that hangs on an untested input (reason under each frame)")
    e = s["error_m"]
    if e:
        out.append(
            f"position error vs truth: median {e['median'] * 100:.2f} cm, mean {e['mean'] * 100:.2f} cm, 95th {e['p95'] * 100:.2f} cm (n={e['n']})"
        )
    for w in s["warnings"]:
        out.append(f"warning: {w}")
    return "\n".join(out)


def no_result_reason(res, rec) -> str | None:
    """None when some frame was located; else why not, in words."""
    from occjax.cli.decode import track_reason

    if any(f["status"] in ("ok", "unverified") for f in res.frames):  # unverified: a position, with its caveat
        return None
    skipped = [f for f in res.frames if f["status"].startswith("skipped")]
    if len(skipped) == len(res.frames):
        return f"nothing located: all {len(res.frames)} frame(s) of {rec.path} are missing or unreadable"
    if not any(t.get("id") is not None for t in res.tracks):
        why = sorted({track_reason(t, rec, skipped) for t in res.tracks}) or ["no modulated LED found"]
        return f"nothing located: no LED ID decoded in {rec.path} ({'; '.join(why)})"
    counts = res.summary()["status_counts"]
    return f"nothing located in {rec.path}: frame statuses {counts}"


def run(args) -> int:
    import json

    from occjax import compiled

    compiled.prefetch()  # the stored programs load on the other core while the frames are decoded
    from occjax.cli import EXIT_NO_RESULT, EXIT_OK
    from occjax.cli._progress import Progress
    from occjax.cli.decode import track_reason
    from occjax.io import read_recording
    from occjax.locate import locate_recording
    from occjax.locate_settings import LocateSettings

    settings = LocateSettings.from_args(args)
    rec = read_recording(args.recording)
    n = rec.n_frames if args.max_frames is None else min(rec.n_frames, args.max_frames)
    prog = Progress(not args.no_progress)
    seen = [0]

    def count(k):
        seen[0] += k
        prog.count(min(seen[0], n), n)

    def stage(name):
        if name == "decoding":
            prog.stage(f"decoding {n} frames of {rec.path}", f"decoded {n} frames")
        else:
            prog.stage(
                f"solving {n} frames ({settings.method}; the first run compiles the solver, later runs load it "
                "from the cache)",
                f"solved {n} frames",
            )

    res = locate_recording(rec, settings, progress=count, stage=stage)
    prog.done()
    failed = no_result_reason(res, rec)
    if args.json:
        doc = json.loads(res.to_json())
        skipped = [f for f in res.frames if f["status"].startswith("skipped")]
        for t in doc["summary"]["tracks"]:
            t["reason"] = track_reason(t, rec, skipped)
        sys.stdout.write(json.dumps({"format": FORMAT, **doc}, indent=1) + "\n")
    else:
        print(format_table(res))
        print(format_summary(res))
    if failed:
        print(f"occjax locate: {failed}", file=sys.stderr)
    return EXIT_NO_RESULT if failed else EXIT_OK

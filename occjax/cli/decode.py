"""``occjax decode REC [--json]``: LED IDs, centres and symbols of a recording."""

from __future__ import annotations

import sys
import warnings


def register(subparsers):
    p = subparsers.add_parser("decode", help="decode LED IDs, centres and symbols from a recording")
    p.add_argument("recording", help="recording directory (meta.json + frames)")
    p.add_argument("--json", action="store_true", help="print one JSON document instead of tables")
    p.add_argument("--row-time-s", type=float, default=None, help="override the recording's row_time_s")
    p.add_argument("--max-frames", type=int, default=None, help="decode at most this many frames")
    p.add_argument("--min-led-px", type=float, default=20.0, help="smallest LED image diameter to look for (px)")
    p.add_argument("--frames", action="store_true", help="with the table output, also list every frame's LEDs")
    p.set_defaults(func=run)


def _fmt(v, spec):
    return "-" if v is None else format(v, spec)


def run(args) -> int:
    from occjax.decode import decode_recording
    from occjax.io import read_recording

    rec = read_recording(args.recording)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # they are collected in result.warnings and printed below
        res = decode_recording(rec, row_time_s=args.row_time_s, max_frames=args.max_frames, min_led_px=args.min_led_px)
    if args.json:
        print(res.to_json())
        return 0
    out = sys.stdout
    info = res.info
    print(
        f"{rec.path}: {info['frames_decoded']} frames decoded, {info['frames_skipped']} skipped; "
        f"row_time_s={info['row_time_s']:.4g} ({info['row_time_source']}), scheme {info['scheme']}",
        file=out,
    )
    print(f"{'track':>5} {'id':>4} {'status':>12} {'conf':>6} {'frames':>6} {'freq_hz':>8}  stream", file=out)
    for t in res.tracks:
        print(
            f"{t['track']:>5} {_fmt(t['id'], 'd'):>4} {t['status']:>12} {t['confidence']:6.3f} {t['frames']:>6} "
            f"{t['freq_hz']:8.0f}  {t.get('stream', '')[:48]}",
            file=out,
        )
    if args.frames:
        print(
            f"{'frame':>5} {'track':>5} {'id':>4} {'x_px':>8} {'y_px':>8} {'r_px':>6} "
            f"{'freq_hz':>8} {'sym':>4} {'conf':>6}",
            file=out,
        )
        for fr in res.frames:
            for d in fr["leds"]:
                sym = "b" if d.get("boundary") else _fmt(d["symbol"], "d")
                print(
                    f"{fr['index']:>5} {d['track']:>5} {_fmt(d['id'], 'd'):>4} {d['center_px'][0]:8.2f} "
                    f"{d['center_px'][1]:8.2f} {d['radius_px']:6.2f} {d['freq_hz']:8.0f} {sym:>4} "
                    f"{_fmt(d['confidence'], '6.3f'):>6}",
                    file=out,
                )
    for s in res.skipped:
        print(f"skipped frame {s['index']} ({s['name']}): {s['reason']}", file=out)
    for w in res.warnings:
        print(f"warning: {w}", file=out)
    return 0

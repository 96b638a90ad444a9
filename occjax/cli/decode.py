"""``occjax decode REC [--json]``: LED IDs, centres and symbols of a recording."""

from __future__ import annotations

import json
import sys
import warnings

FORMAT = "occjax-decode/1"  # the --json document: {"format", "frames", "tracks", "warnings", "skipped", "info"}


def register(subparsers):
    p = subparsers.add_parser(
        "decode",
        help="decode LED IDs, centres and symbols from a recording",
        description="Find the LEDs in every frame, measure their stripes (subcarrier, symbol), track them across "
        "frames and decode each track's ID against the recording's LED map. Prints a table of tracks (and with "
        f"--frames every LED of every frame) or, with --json, one {FORMAT} document. Exit status 3 when no LED "
        "ID was decoded (every track's reason is printed).",
    )
    p.add_argument("recording", help="recording directory (meta.json + frames)")
    p.add_argument("--json", action="store_true", help="print one JSON document instead of tables")
    p.add_argument("--row-time-s", type=float, default=None, help="override the recording's row_time_s")
    p.add_argument("--max-frames", type=int, default=None, help="decode at most this many frames")
    p.add_argument("--min-led-px", type=float, default=20.0, help="smallest LED image diameter to look for (px)")
    p.add_argument("--frames", action="store_true", help="with the table output, also list every frame's LEDs")
    p.set_defaults(func=run)


def _fmt(v, spec):
    return "-" if v is None else format(v, spec)


def track_reason(track: dict, rec, skipped: list) -> str | None:
    """Why a track got no ID (None when it has one), in words, from the decoder's fields."""
    if track.get("id") is not None:
        return None
    status = track.get("status", "?")
    lost = f"; {len(skipped)} frame(s) skipped (missing or unreadable)" if skipped else ""
    if status == "insufficient":
        if rec.scheme == "2fsook":
            p = rec.line_code.packet_length
            n = track.get("symbols_known", 0)
            return (
                f"insufficient: {n} symbol(s) observed ({track.get('frames', '?')} frames), a packet has {p}: the "
                f"LED must be seen in at least {p} frames (one symbol per frame){lost}"
            )
        return f"insufficient: seen in {track.get('frames', '?')} frame(s){lost}"
    if status == "ambiguous":
        alt = ", ".join(f"{a[0]}" for a in track.get("alternatives") or [] if a) or "-"
        return (
            f"ambiguous: best ID {track.get('best_id')} with confidence {track.get('confidence', 0):.3f} "
            f"(needs 0.99); candidates {alt}{lost}"
        )
    if status == "inconsistent":
        return (
            f"inconsistent: the symbols do not repeat as one packet ({track.get('mismatches', '?')} mismatches){lost}"
        )
    if status == "unmatched":
        return f"unmatched: {track.get('freq_hz', float('nan')):.0f} Hz is no tone of the LED map"
    return f"{status}{lost}"


def no_result_reason(res, rec) -> str | None:
    """None when some LED ID was decoded; else why not (all frames missing, or every track's reason)."""
    if any(t.get("id") is not None for t in res.tracks):
        return None
    n = rec.n_frames
    if not res.frames:
        return f"nothing decoded: all {n} frame(s) of {rec.path} are missing or unreadable" if n else "no frames"
    if not res.tracks:
        return f"nothing decoded: no modulated LED found in {len(res.frames)} frame(s) of {rec.path}"
    why: dict[str, list] = {}
    for t in res.tracks:
        why.setdefault(track_reason(t, rec, res.skipped), []).append(t["track"])
    reasons = "; ".join(f"track(s) {', '.join(map(str, k))}: {r}" for r, k in why.items())
    return f"no LED ID decoded in {rec.path}: {reasons}"


def run(args) -> int:
    from occjax.decode import decode_recording
    from occjax.io import read_recording

    rec = read_recording(args.recording)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # they are collected in result.warnings and printed below
        res = decode_recording(rec, row_time_s=args.row_time_s, max_frames=args.max_frames, min_led_px=args.min_led_px)
    from occjax.cli import EXIT_NO_RESULT, EXIT_OK

    failed = no_result_reason(res, rec)
    status = EXIT_NO_RESULT if failed else EXIT_OK
    if args.json:
        doc = json.loads(res.to_json())
        for t in doc["tracks"]:
            t["reason"] = track_reason(t, rec, res.skipped)
        print(json.dumps({"format": FORMAT, **doc}))
        if failed:
            print(f"occjax decode: {failed}", file=sys.stderr)
        return status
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
    for t in res.tracks:
        why = track_reason(t, rec, res.skipped)
        if why:
            print(f"track {t['track']}: no ID: {why}", file=out)
    for s in res.skipped:
        print(f"skipped frame {s['index']} ({s['name']}): {s['reason']}", file=out)
    for w in res.warnings:
        print(f"warning: {w}", file=out)
    if failed:
        print(f"occjax decode: {failed}", file=sys.stderr)
    return status

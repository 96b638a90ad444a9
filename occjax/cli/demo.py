"""``occjax demo``: decode and locate the shipped default recording and print what was computed."""

from __future__ import annotations

from pathlib import Path

DEFAULT = Path(__file__).resolve().parents[2] / "datasets" / "default"
REGENERATE = "occjax simulate --scenario paper-table3 --frames 36 --seed 2019 --out datasets/default --overwrite"


def register(sub):
    p = sub.add_parser("demo", help="run the pipeline on the shipped default recording", description=__doc__)
    p.add_argument("--recording", default=str(DEFAULT), help=f"recording to use (default {DEFAULT})")
    p.add_argument(
        "--method", choices=("joint", "paper"), default="joint", help="solver, as for occjax locate (default joint)"
    )
    p.set_defaults(func=run)


def run(args) -> int:
    from occjax import compiled

    compiled.prefetch()  # the stored programs load on the other core while the frames are decoded
    from occjax.cli.locate import format_summary
    from occjax.io import read_recording
    from occjax.locate import locate_recording

    path = Path(args.recording)
    if not (path / "meta.json").is_file():
        raise FileNotFoundError(f"{path} is not a recording; regenerate the default with: {REGENERATE}")
    rec = read_recording(path)
    print(
        f"recording {path}: {rec.width}x{rec.height}, {rec.n_frames} frames, {len(rec.leds)} LEDs in the map "
        f"(ids {[led['id'] for led in rec.leds]}), row time {rec.row_time_s and rec.row_time_s * 1e6:.2f} us"
    )
    res = locate_recording(rec, method=args.method)
    print("decoded tracks:")
    for t in res.tracks:
        print(
            f"  track {t['track']}: id {t['id']} ({t['status']}, confidence {t.get('confidence', 0):.3f}), "
            f"{t['frames']} frames, subcarrier {t['freq_hz']:.0f} Hz"
        )
    ok = [f for f in res.frames if f["status"] == "ok"]
    if ok:
        last = ok[-1]
        x, y, z = last["position_m"]
        s = last["sigma_m"]
        sig = f" +- ({s[0] * 100:.1f}, {s[1] * 100:.1f}, {s[2] * 100:.1f}) cm" if s else ""
        print(f"frame {last['index']}: camera at ({x:.3f}, {y:.3f}, {z:.3f}) m{sig}, LEDs {last['leds']}")
    print(format_summary(res))
    from occjax.cli import EXIT_NO_RESULT

    return 0 if ok else EXIT_NO_RESULT

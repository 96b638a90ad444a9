"""What the recording-level model costs in ``occjax fit``: per frame, decode + solve with the
recording model (the default) against decode + the per-frame solve (``per_frame=True``), measured
in the same run on the same decoded frames (docs/recording-model.md, issue 14: at most 2x).

    python benchmarks/bench_recording_model.py [--frames 150 200] [--repeat 3] [--out benchmarks/results/recording_model.json]

Recordings: ``paper-table3`` (static, tremor) and ``paper-walk`` (moving, rolling shutter), each
simulated once with seed 7 and cached under ``benchmarks/data``. Each solve runs once to compile
(the persistent compilation cache may make that fast) and then ``--repeat`` times; the best time
is kept. The decode is timed once (it is the same for both).
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "benchmarks" / "data"


def ensure(scenario: str, n: int) -> Path:
    path = DATA / f"{scenario}-{n}"
    if not (path / "meta.json").is_file():
        cmd = [sys.executable, "-m", "occjax", "simulate", "--scenario", scenario, "--frames", str(n)]
        subprocess.run([*cmd, "--seed", "7", "--out", str(path), "--overwrite"], check=True, cwd=ROOT)
    return path


def best_time(fn, repeat: int) -> tuple[float, float, object]:
    """(first call s, best of ``repeat`` further calls s, last result)."""
    t0 = time.perf_counter()
    out = fn()
    first = time.perf_counter() - t0
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return first, best, out


def bench(scenario: str, n: int, repeat: int) -> dict:
    from occjax.decode import decode_recording
    from occjax.io import read_recording
    from occjax.locate import locate_recording

    rec = read_recording(ensure(scenario, n))
    t0 = time.perf_counter()
    dec = decode_recording(rec)
    decode_s = time.perf_counter() - t0
    row = {"scenario": scenario, "frames": n, "decode_s": decode_s}
    for name, per_frame in (("per_frame", True), ("recording", False)):
        first, best, res = best_time(lambda pf=per_frame: locate_recording(rec, decoded=dec, per_frame=pf), repeat)
        n_ok = sum(f["status"] == "ok" for f in res.frames)
        row[name] = {"first_s": first, "solve_s": best, "n_ok": n_ok}
    pf, rm = row["per_frame"]["solve_s"], row["recording"]["solve_s"]
    row["fit_ms_per_frame"] = {"per_frame": 1e3 * (decode_s + pf) / n, "recording": 1e3 * (decode_s + rm) / n}
    row["fit_ratio"] = (decode_s + rm) / (decode_s + pf)
    row["solve_ratio"] = rm / pf
    return row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", nargs=2, type=int, default=(150, 200), metavar=("TABLE3", "WALK"))
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "recording_model.json")
    a = ap.parse_args(argv)
    rows = []
    for scenario, n in zip(("paper-table3", "paper-walk"), a.frames, strict=True):
        r = bench(scenario, n, a.repeat)
        rows.append(r)
        print(
            f"{scenario:13s} {n:4d} frames: decode {r['decode_s']:.2f} s; solve per-frame {r['per_frame']['solve_s']:.2f} s, "
            f"recording {r['recording']['solve_s']:.2f} s; fit per frame {r['fit_ms_per_frame']['per_frame']:.1f} -> "
            f"{r['fit_ms_per_frame']['recording']:.1f} ms ({r['fit_ratio']:.2f}x; solve {r['solve_ratio']:.2f}x)",
            flush=True,
        )
    out = {"machine": platform.processor() or platform.machine(), "python": platform.python_version(), "rows": rows}
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(out, indent=1))
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()

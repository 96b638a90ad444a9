"""End-to-end fit throughput on one core and peak memory of a long recording.

    python benchmarks/bench_fit.py [--frames 1000] [--memory-frames 10000] [--out benchmarks/results/fit.json]

1. A ``paper-table3`` recording of ``--frames`` frames (simulated once, cached under
   ``benchmarks/data``) is decoded and solved by ``occjax.locate.locate_recording`` (batched:
   ``jit(vmap)`` over chunks of frames), reporting the decode/solve split and frames/s, against
   a naive loop of the same code: the same decode, then ``solve_frame`` frame by frame.
2. Peak RSS of ``occjax fit`` on a ``--memory-frames`` recording (its frame list cycles over the
   cached frames, so every frame is still read and decoded from disk) in a fresh process.
Run with one core: ``taskset -c 0`` is applied to the child processes when available.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "benchmarks" / "data"


def ensure_recording(n: int) -> Path:
    path = DATA / f"paper-table3-{n}"
    if not (path / "meta.json").is_file():
        subprocess.run(
            [sys.executable, "-m", "occjax", "simulate", "--scenario", "paper-table3", "--frames", str(n), "--seed", "7", "--out", str(path), "--overwrite"],
            check=True,
            cwd=ROOT,
        )
    return path


def cycled_recording(src: Path, n: int, data: Path = DATA) -> Path:
    """A recording of ``n`` frames (under ``data``) whose frame list cycles over ``src``'s files."""
    dst = data / f"cycled-{n}"
    if (dst / "meta.json").is_file():
        return dst
    shutil.rmtree(dst, ignore_errors=True)
    meta = json.loads((src / "meta.json").read_text())
    k = meta["frames"]["count"]
    meta["frames"] = [str(src / (meta["frames"]["pattern"] % (i % k))) for i in range(n)]
    dst.mkdir(parents=True)
    (dst / "meta.json").write_text(json.dumps(meta))
    for name in ("imu.csv", "truth.csv"):
        lines = (src / name).read_text().splitlines()
        body = [ln.split(",", 1)[1] for ln in lines[1:]]
        out = [lines[0]] + [f"{i},{body[i % k]}" for i in range(n)]
        (dst / name).write_text("\n".join(out) + "\n")
    return dst


CHILD_THROUGHPUT = r"""
import json, sys, time
import numpy as np
from occjax.io import read_recording
from occjax.locate import locate_recording, frames_to_arrays, resolve_intrinsics, _imu_for, DEFAULT_PIXEL_SIGMA
from occjax.decode import decode_recording
from occjax.geometry.solve import solve_frame
rec = read_recording(sys.argv[1])
locate_recording(rec, max_frames=70)                      # warm-up: compile the batched shapes
t0 = time.perf_counter(); res = locate_recording(rec); t1 = time.perf_counter()
s = res.summary()
# naive: the same decode, then one jitted solve per frame in a Python loop
t2 = time.perf_counter(); dec = decode_recording(rec); t3 = time.perf_counter()
idx, pts, world, mask, ids = frames_to_arrays(dec.frames, rec.led_positions())
rp, sg = _imu_for(rec, idx)
intr = resolve_intrinsics(rec)
def one(k):
    return solve_frame(pts[k], world[k], mask[k], focal_px=intr.focal_px, imu_rp=rp[k], imu_sigma_rad=sg[k],
                       pixel_sigma=DEFAULT_PIXEL_SIGMA, cx=intr.cx, cy=intr.cy)
one(0).position_m.block_until_ready()
t4 = time.perf_counter()
for k in range(len(idx)):
    one(k).position_m.block_until_ready()
t5 = time.perf_counter()
n = len(idx)
print(json.dumps({"frames": n, "batched": {"total_s": t1 - t0, "decode_s": s["timing"]["decode_s"], "solve_s": s["timing"]["solve_s"],
      "frames_per_s": n / (t1 - t0), "solve_frames_per_s": n / s["timing"]["solve_s"], "n_ok": s["n_ok"], "error_m": s["error_m"]},
      "naive_loop": {"decode_s": t3 - t2, "solve_s": t5 - t4, "frames_per_s": n / ((t3 - t2) + (t5 - t4)), "solve_frames_per_s": n / (t5 - t4)}}))
"""

CHILD_MEMORY = r"""
import json, resource, sys, time
from occjax.fit import fit
t0 = time.perf_counter()
s = fit([sys.argv[1]], sys.argv[2], progress=False)
print(json.dumps({"frames": s["n_frames"], "frames_ok": s["n_frames_ok"], "wall_s": time.perf_counter() - t0,
                  "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def _child(code: str, *args) -> dict:
    cmd = [sys.executable, "-c", code, *map(str, args)]
    if shutil.which("taskset"):
        cmd = ["taskset", "-c", "0", *cmd]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"}
    out = subprocess.run(cmd, check=True, capture_output=True, text=True, cwd=ROOT, env=env)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--memory-frames", type=int, default=10000)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "fit.json"))
    args = ap.parse_args()
    rec = ensure_recording(args.frames)
    result = {"machine": {"python": platform.python_version(), "cpu": platform.processor() or platform.machine(), "cores_used": 1}}
    result["throughput"] = _child(CHILD_THROUGHPUT, rec)
    t = result["throughput"]
    t["speedup_batched_vs_naive_end_to_end"] = t["batched"]["frames_per_s"] / t["naive_loop"]["frames_per_s"]
    t["speedup_batched_vs_naive_solve"] = t["batched"]["solve_frames_per_s"] / t["naive_loop"]["solve_frames_per_s"]
    print(json.dumps(result["throughput"], indent=1))
    if args.memory_frames:
        big = cycled_recording(rec, args.memory_frames)
        out_dir = DATA / f"fit-out-{args.memory_frames}"
        shutil.rmtree(out_dir, ignore_errors=True)
        result["memory"] = _child(CHILD_MEMORY, big, out_dir)
        result["memory"]["limit_mib"] = 2048
        print(json.dumps(result["memory"], indent=1))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

"""XLA compile time of the joint solver with and without occjax's compiler options, in one process.

    python benchmarks/bench_compile_options.py [--rounds 2] [--frames 64] [--out benchmarks/results/compile_options.json]

One lowering of ``vmap(_solve_one)`` (``solve_batch``'s program: 64 frames, focal prior, optimistix
LM) is compiled alternately with ``occjax.compiled.COMPILER_OPTIONS`` and with XLA's defaults
(in-memory caches cleared before each, the persistent cache off). Reports wall and CPU seconds of each compilation, the CPU time of a
call of each executable (median of 10) and whether the two give the same bits.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

os.environ.setdefault("OCCJAX_JAX_CACHE", "")  # no persistent cache: every compilation is real

import jax
import numpy as np

from occjax import compiled
from occjax.geometry.solve import _solve_one, problem

ROOT = Path(__file__).resolve().parent.parent


def frames(F, seed=1):
    import cv2

    rng = np.random.default_rng(seed)
    leds = np.array([[-0.5, -0.35, 3.0], [0.5, -0.35, 3.0], [-0.5, 0.35, 3.0], [0.5, 0.35, 3.0]])
    pts = np.empty((F, 4, 2))
    for k in range(F):
        C = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(1.0, 2.0)])
        R, _ = cv2.Rodrigues(rng.uniform(-0.2, 0.2, 3))
        Xc = (leds - C) @ R.T
        pts[k] = 650.0 * Xc[:, :2] / Xc[:, 2:] + [399.5, 299.5] + rng.normal(0, 0.3, (4, 2))
    return pts, np.broadcast_to(leds, (F, 4, 3)).copy(), np.ones((F, 4), bool)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--frames", type=int, default=64)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "compile_options.json"))
    args = ap.parse_args()
    pts, world, mask = frames(args.frames)
    obs, cam, js = problem(pts, world, mask, focal_prior=(650.0, 65.0), pixel_sigma=0.3, cx=399.5, cy=299.5)
    lowered = jax.jit(lambda o, c: jax.vmap(lambda o, c: _solve_one(o, c, js))(o, c)).lower(obs, cam)
    runs, outs = [], {}
    for rnd in range(args.rounds):
        for name in ("options", "defaults"):
            opts = dict(compiled.COMPILER_OPTIONS) if name == "options" else {}
            jax.clear_caches()  # every compilation is a real one (no in-memory executable)
            t0, c0 = time.perf_counter(), time.process_time()
            exe = lowered.compile(compiler_options=opts)
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            out = jax.block_until_ready(exe(obs, cam))
            call = []
            for _ in range(10):
                q = time.process_time()
                jax.block_until_ready(exe(obs, cam))
                call.append(time.process_time() - q)
            outs.setdefault(name, out)
            runs.append({"round": rnd, "compile": name, "compile_wall_s": wall, "compile_cpu_s": cpu,
                         "call_cpu_ms": 1e3 * float(np.median(call)), "load_avg": os.getloadavg()[0]})  # fmt: skip
            print(runs[-1], flush=True)
    same = all(
        np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True)
        for a, b in zip(
            jax.tree_util.tree_leaves(outs["options"]), jax.tree_util.tree_leaves(outs["defaults"]), strict=True
        )
    )
    cpu = {n: [r["compile_cpu_s"] for r in runs if r["compile"] == n] for n in ("options", "defaults")}
    result = {
        "compiler_options": compiled.COMPILER_OPTIONS,
        "frames": args.frames,
        "jax": jax.__version__,
        "cores": os.cpu_count(),
        "runs": runs,
        "compile_cpu_ratio_options_vs_defaults": float(np.median(cpu["options"]) / np.median(cpu["defaults"])),
        "outputs_bit_identical": bool(same),
    }
    Path(args.out).write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps({k: v for k, v in result.items() if k != "runs"}, indent=1))


if __name__ == "__main__":
    main()

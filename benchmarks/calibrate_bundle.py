"""Speed of the block-structured bundle (Schur complement LM) vs a dense optimistix LM.

Also times the whole ``calibrate_focal`` pipeline (init, screening, robust and final solves,
CRLB) on the same data. Same problem, same start: 200 frames x 9 LEDs (+-25 deg tilt, 0.3 px noise), f free, poses
initialised from the truth perturbed (1 deg, 2 cm) and f from 620 px. Times are steady state
(compiled), median of repeats. Prints and saves JSON.

    python benchmarks/calibrate_bundle.py [--frames 200] [--out benchmarks/results/calibrate_bundle.json]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

import occjax  # noqa: F401
from occjax.calibrate import bundle
from occjax.calibrate.identifiability import random_capture_set


def timeit(fn, repeats):
    fn()  # compile / warm
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", default="benchmarks/results/calibrate_bundle.json")
    a = ap.parse_args()
    rng = np.random.default_rng(0)
    F = a.frames
    cs = random_capture_set(rng, F, 25.0)
    L = cs["world"].shape[0]
    uv = jnp.asarray(cs["uv"] + rng.normal(0, 0.3, cs["uv"].shape))
    world = jnp.broadcast_to(jnp.asarray(cs["world"]), (F, L, 3))
    mask = jnp.asarray(cs["mask"])
    sigma = jnp.full((F, L), 0.3)
    poses0 = jnp.asarray(
        np.concatenate(
            [cs["rvecs"] + np.radians(1) * rng.normal(size=(F, 3)), cs["tvecs"] + 0.02 * rng.normal(size=(F, 3))], 1
        )
    )
    theta0 = jnp.array([620.0, 0.0, 0.0])
    free = jnp.array([1.0, 0.0, 0.0])

    def ours():
        s = bundle.lm_solve(poses0, theta0, world, uv, sigma, mask, free, loss="linear")
        return jax.block_until_ready(s["theta"])

    def resid(x, _):
        poses = x[:-1].reshape(F, 6)
        th = jnp.array([x[-1], 0.0, 0.0])
        return bundle.residuals(poses, th, world, uv, sigma, mask).ravel()

    solver = optx.LevenbergMarquardt(rtol=1e-10, atol=1e-10)
    x0 = jnp.concatenate([poses0.ravel(), theta0[:1]])

    @jax.jit
    def dense(x0):
        return optx.least_squares(resid, solver, x0, max_steps=200, throw=False).value

    def baseline():
        return jax.block_until_ready(dense(x0))

    from occjax.calibrate.focal import calibrate_focal

    uv_np, mask_np = np.asarray(uv), np.asarray(mask)

    def pipeline():  # init (homographies + PnP) + gross screen + robust + final LS + CRLB
        return calibrate_focal(cs["world"], uv_np, mask_np, 0.3, cx=0.0, cy=0.0)

    t_pipe = timeit(pipeline, max(1, a.repeats // 2))
    f_ours = float(ours()[0])
    f_dense = float(baseline()[-1])
    t_ours = timeit(ours, a.repeats)
    t_dense = timeit(baseline, max(1, a.repeats // 2))
    out = dict(
        frames=F,
        leds=L,
        focal_ours=f_ours,
        focal_dense=f_dense,
        seconds_ours=t_ours,
        seconds_optimistix_dense_lm=t_dense,
        seconds_full_calibrate_focal=t_pipe,
        speedup=t_dense / t_ours,
        device=str(jax.devices()[0]),
    )
    print(json.dumps(out, indent=1))
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()

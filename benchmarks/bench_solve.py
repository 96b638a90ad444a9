"""Throughput of the joint solver (one CPU core) vs a Python loop of scipy least_squares and of
cv2.solvePnP, on the same problems, in the same run.

Problems: ceiling LEDs, camera 1.5-2.5 m below, tilt up to 0.3 rad, any yaw, 0.5 px noise.
- occjax joint (focal estimated, IMU roll/pitch priors): ``solve_batch`` = jit(vmap) over B frames,
  init and Laplace covariance included; methods "fast" (own Marquardt loop) and optimistix LM, each
  with a short first pass and a re-solve of the unconverged frames; also with the focal known.
- scipy: ``least_squares(method="lm")`` per frame on the same whitened residuals (focal estimated,
  IMU priors), started from the same closed-form init (init time not charged to scipy).
- OpenCV: ``cv2.solvePnP`` per frame with the focal length known (SQPNP and ITERATIVE).

Usage: python benchmarks/bench_solve.py [--frames 2000] [--leds 6] [--repeats 3]
Writes benchmarks/results/bench_solve.json.
"""

from __future__ import annotations

import os

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")
try:
    os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
except (AttributeError, OSError):
    pass

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import cv2  # noqa: E402
import jax  # noqa: E402
import numpy as np  # noqa: E402
from scipy.optimize import least_squares  # noqa: E402

import occjax  # noqa: E402, F401
from occjax import geometry as cam  # noqa: E402
from occjax.geometry.solve import Marquardt, initial_guess, problem, solve_batch  # noqa: E402

F, CX, CY = 600.0, 400.0, 300.0
K = np.array([[F, 0, CX], [0, F, CY], [0, 0, 1.0]])
SIGMA, IMU_SIGMA = 0.5, np.deg2rad(0.5)


def problems(B, N, seed=0):
    rng = np.random.default_rng(seed)
    leds = np.concatenate([rng.uniform(-1.2, 1.2, (B, N, 2)), np.full((B, N, 1), 3.0)], -1)
    C = np.c_[rng.uniform(-0.4, 0.4, (B, 2)), 3.0 - rng.uniform(1.5, 2.5, B)]
    rp = rng.uniform(-0.3, 0.3, (B, 2))
    yaw = rng.uniform(-np.pi, np.pi, B)
    rv, tv = cam.pose_from_attitude(C, rp[:, 0], rp[:, 1], yaw)
    uv = np.stack(
        [cv2.projectPoints(leds[b], np.asarray(rv[b]), np.asarray(tv[b]), K, None)[0][:, 0] for b in range(B)]
    )
    uv = uv + rng.normal(0, SIGMA, uv.shape)
    rp_meas = rp + rng.normal(0, IMU_SIGMA, rp.shape)
    return leds, uv, C, rp_meas


def _R_wc_to_rp(R_wc):
    return np.arctan2(R_wc[2, 1], R_wc[2, 2]), np.arcsin(np.clip(-R_wc[2, 0], -1, 1))


def scipy_residual(p, leds, uv, rp):
    R = cv2.Rodrigues(p[:3])[0]
    C, f = p[3:6], p[6]
    Xc = (leds - C) @ R.T
    pr = f * Xc[:, :2] / Xc[:, 2:3] + [CX, CY]
    roll, pitch = _R_wc_to_rp(R.T)
    d = np.arctan2(np.sin([roll - rp[0], pitch - rp[1]]), np.cos([roll - rp[0], pitch - rp[1]]))
    return np.concatenate([((pr - uv) / SIGMA).ravel(), d / IMU_SIGMA])


def timeit(fn, repeats):
    best = np.inf
    out = None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=2000)
    ap.add_argument("--leds", type=int, default=6)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--scipy-frames", type=int, default=300, help="frames for the (slow) scipy loop")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "bench_solve.json"))
    a = ap.parse_args()
    B, N = a.frames, a.leds
    cv2.setNumThreads(1)
    leds, uv, C, rp = problems(B, N)
    kw = dict(cx=CX, cy=CY, pixel_sigma=SIGMA, imu_rp=rp, imu_sigma_rad=IMU_SIGMA)

    variants = {
        "joint_fast": dict(solver=Marquardt(), first_pass_steps=8),
        "joint_optimistix_lm": dict(first_pass_steps=12),
        "joint_fast_focal_known": dict(solver=Marquardt(), first_pass_steps=8, focal_px=F),
        "joint_optimistix_lm_focal_known": dict(first_pass_steps=12, focal_px=F),
    }
    joint_res = {}
    sols = {}
    for name, v in variants.items():
        fn = lambda v=v: jax.block_until_ready(solve_batch(uv, leds, **kw, **v))
        t0 = time.perf_counter()
        fn()
        compile_s = time.perf_counter() - t0
        t, sol = timeit(fn, a.repeats)
        sols[name] = sol
        joint_res[name] = dict(
            options={k: (type(val).__name__ if k == "solver" else val) for k, val in v.items()},
            seconds=t,
            solves_per_s=B / t,
            first_call_s=compile_s,
            ok_fraction=float(np.mean(np.asarray(sol.status) == 0)),
            median_err_m=float(np.median(np.linalg.norm(np.asarray(sol.position_m) - C, axis=1))),
            median_iters=float(np.median(np.asarray(sol.n_iter))),
        )
        print(name, joint_res[name], flush=True)
    sol = sols["joint_fast"]
    both = (np.asarray(sol.status) == 0) & (np.asarray(sols["joint_optimistix_lm"].status) == 0)
    dpos = np.abs(np.asarray(sols["joint_optimistix_lm"].position_m) - np.asarray(sol.position_m))[both]
    agree_lm = dict(max_m=float(np.max(dpos)), median_m=float(np.median(dpos)), frames=int(both.sum()))

    # scipy: same residuals and init
    S = min(a.scipy_frames, B)
    obs, camera, js = problem(uv[:S], leds[:S], **{**kw, "imu_rp": rp[:S]})
    R0, C0, f0 = jax.jit(jax.vmap(lambda o, c: initial_guess(o, c, js)))(obs, camera)
    R0, C0, f0 = np.asarray(R0), np.asarray(C0), np.asarray(f0)
    x0 = [np.r_[cv2.Rodrigues(R0[b])[0].ravel(), C0[b], f0[b]] for b in range(S)]

    def scipy_loop():
        return [least_squares(scipy_residual, x0[b], args=(leds[b], uv[b], rp[b]), method="lm").x for b in range(S)]

    t_scipy, xs = timeit(scipy_loop, 1)
    err_scipy = np.linalg.norm(np.array([x[3:6] for x in xs]) - C[:S], axis=1)
    agree = np.max(np.abs(np.array([x[3:6] for x in xs]) - np.asarray(sol.position_m)[:S]), axis=1)

    res = {}
    for name, flag in (("sqpnp", cv2.SOLVEPNP_SQPNP), ("iterative", cv2.SOLVEPNP_ITERATIVE)):

        def loop(flag=flag):
            return [cv2.solvePnP(leds[b], uv[b], K, None, flags=flag) for b in range(B)]

        t, outs = timeit(loop, a.repeats)
        pos = np.array([-(cv2.Rodrigues(o[1])[0].T @ o[2]).ravel() for o in outs])
        res[name] = dict(seconds=t, solves_per_s=B / t, median_err_m=float(np.median(np.linalg.norm(pos - C, axis=1))))

    out = {
        "machine": platform.processor() or platform.machine(),
        "cores_used": 1,
        "jax": jax.__version__,
        "opencv": cv2.__version__,
        "frames": B,
        "leds": N,
        "pixel_sigma": SIGMA,
        "joint": joint_res,
        "abs_diff_fast_vs_optimistix_ok_frames": agree_lm,
        "scipy_least_squares_loop": dict(
            frames=S,
            seconds=t_scipy,
            solves_per_s=S / t_scipy,
            median_err_m=float(np.median(err_scipy)),
            max_abs_diff_vs_joint_m=float(np.max(agree)),
        ),
        "opencv_solvepnp_loop_focal_known": res,
    }
    sp = out["scipy_least_squares_loop"]["solves_per_s"]
    out["ratios"] = {}
    for name, r in joint_res.items():
        out["ratios"][f"{name}_vs_scipy"] = r["solves_per_s"] / sp
        for cvn in ("sqpnp", "iterative"):
            out["ratios"][f"{name}_vs_opencv_{cvn}"] = r["solves_per_s"] / res[cvn]["solves_per_s"]
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(out, indent=2))
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()

"""Start-up: the first solve, emcee posterior and calibration of a fresh process, cold and warm.

    python benchmarks/bench_startup.py [--baseline REF] [--rounds 2] [--cases solve,emcee,calibration,locate]
                                       [--out benchmarks/results/startup.json]

Each case runs in a fresh interpreter and reports its import time (NumPy, OpenCV, JAX and the
occjax modules of the three cases), the wall time and process CPU (all threads) of its first
call (tracing, compilation or loading included) and of a second call with new data of the same
shapes (steady state). ``cold``: empty JAX compilation cache and exported programs
(``occjax.compiled``); ``warm``: both filled by the cold run. Measured in the same run for this checkout and for
``--baseline`` (``git archive`` of that commit), alternating, each with its own caches.

Cases (synthetic frames, 4 LEDs on a 1 x 0.7 m grid at 3 m, camera 1-2 m below, tilted <= 12 deg):

- ``solve``: ``geometry.solve_batch`` of 64 frames with a focal prior (what ``fit``/``locate`` run);
- ``emcee``: ``uncertainty.sample_posterior`` of one frame (32 walkers, 400 steps);
- ``calibration``: ``calibrate.estimate_shared_focal`` over 24 frames;
- ``locate``: ``locate.locate_recording`` of the shipped default recording (36 frames, decoded
  before the clock starts; the recording-level model, its model check and the per-frame solves
  that start it); the second call solves the same recording again.

Issue 15's goal: each first call <= 1 s warm and <= 10 s cold.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CASES = ("solve", "emcee", "calibration", "locate")

CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
import numpy as np
import cv2
import jax
import occjax
from occjax.geometry import solve
from occjax.uncertainty import mcmc
from occjax.calibrate import focal
from occjax import locate
case = sys.argv[1]
t_import = time.perf_counter() - t0
if case == "locate":
    from occjax.decode import decode_recording
    from occjax.io import read_recording
    rec = read_recording(sys.argv[2])
    dec = decode_recording(rec)

def frames(F, seed):
    rng = np.random.default_rng(seed)
    leds = np.array([[-0.5, -0.35, 3.0], [0.5, -0.35, 3.0], [-0.5, 0.35, 3.0], [0.5, 0.35, 3.0]])
    pts = np.empty((F, 4, 2))
    for k in range(F):
        C = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(1.0, 2.0)])
        rvec = rng.uniform(-0.2, 0.2, 3)
        R, _ = cv2.Rodrigues(rvec)
        Xc = (leds - C) @ R.T
        pts[k] = 650.0 * Xc[:, :2] / Xc[:, 2:] + [399.5, 299.5] + rng.normal(0, 0.3, (4, 2))
    return pts, np.broadcast_to(leds, (F, 4, 3)).copy(), np.ones((F, 4), bool)

def run(seed):
    if case == "locate":
        res = locate.locate_recording(rec, decoded=dec)
        return float(json.loads(res.to_json())["frames"][0]["position_m"][2])
    if case == "solve":
        pts, world, mask = frames(64, seed)
        from occjax.geometry.solve import solve_batch
        s = solve_batch(pts, world, mask, focal_prior=(650.0, 65.0), pixel_sigma=0.3, cx=399.5, cy=299.5)
        return float(np.asarray(s.position_m)[0, 2])
    if case == "emcee":
        from occjax.uncertainty import make_frame, sample_posterior
        pts, world, _ = frames(1, seed)
        d = make_frame(pts[0], world[0], sigma_px=0.3, principal_px=(399.5, 299.5), f_prior_px=650.0, sigma_f_px=65.0)
        post = sample_posterior(d, n_walkers=32, n_steps=400, seed=seed)
        return float(np.asarray(post.position_cov)[2, 2])
    from occjax.calibrate import estimate_shared_focal
    pts, world, mask = frames(24, seed)
    f, _ = estimate_shared_focal(pts, world, mask, cx=399.5, cy=299.5)
    return float(f)

t_prepare = time.perf_counter() - t0 - t_import
t1 = time.perf_counter(); c1 = time.process_time(); v1 = run(1)
t_first, cpu_first = time.perf_counter() - t1, time.process_time() - c1
t2 = time.perf_counter(); c2 = time.process_time(); v2 = run(2)
t_second, cpu_second = time.perf_counter() - t2, time.process_time() - c2
print(json.dumps({"import_s": t_import, "prepare_s": t_prepare, "first_s": t_first, "second_s": t_second, "value": v1,
                  "first_cpu_s": cpu_first, "second_cpu_s": cpu_second, "process_s": time.perf_counter() - t0}))
"""


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", default="HEAD~1", help="git ref of the previous commit ('' to skip)")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--cases", default=",".join(CASES), help="comma-separated subset of " + ",".join(CASES))
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "startup.json"))
    args = ap.parse_args()
    cases = tuple(c for c in args.cases.split(",") if c)
    if unknown := set(cases) - set(CASES):
        raise SystemExit(f"unknown cases: {sorted(unknown)}")
    rev = lambda ref: subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "--short", ref], capture_output=True, text=True, check=True
    ).stdout.strip()
    result = {
        "machine": {"python": platform.python_version(), "cores": os.cpu_count(), "load_avg_start": os.getloadavg()},
        "current": rev("HEAD"),
        "baseline": rev(args.baseline) if args.baseline else None,
        "goal_s": {"warm": 1.0, "cold": 10.0},
    }
    with tempfile.TemporaryDirectory(prefix="bench_startup-") as tmp:
        tmp = Path(tmp)
        trees = {"current": ROOT}
        if args.baseline:
            arch = subprocess.run(["git", "-C", str(ROOT), "archive", args.baseline, "occjax"], capture_output=True)
            (tmp / "baseline").mkdir()
            subprocess.run(["tar", "-x", "-C", str(tmp / "baseline")], input=arch.stdout, check=True)
            trees["baseline"] = tmp / "baseline"
        runs: dict = {n: {c: {"cold": [], "warm": []} for c in cases} for n in trees}
        for rnd in range(args.rounds):
            for case in cases:
                for name, tree in trees.items():
                    jax_cache, export = tmp / f"jax-{name}-{case}", tmp / f"export-{name}-{case}"
                    shutil.rmtree(jax_cache, ignore_errors=True)
                    shutil.rmtree(export, ignore_errors=True)
                    env = {
                        **os.environ,
                        "PYTHONPATH": str(tree),
                        "OCCJAX_JAX_CACHE": str(jax_cache),
                        "OCCJAX_EXPORT_CACHE": str(export),
                    }
                    for mode in ("cold", "warm"):
                        r = subprocess.run(
                            [sys.executable, "-c", CHILD, case, str(ROOT / "datasets" / "default")],
                            cwd=tree,
                            env=env,
                            capture_output=True,
                            text=True,
                        )
                        if r.returncode != 0:
                            raise RuntimeError(f"{name} {case} {mode}: {r.stderr[-2000:]}")
                        runs[name][case][mode].append(json.loads(r.stdout.strip().splitlines()[-1]))
                        print(rnd, name, case, mode, runs[name][case][mode][-1], flush=True)
        summary: dict = {}
        for name in trees:
            summary[name] = {}
            for case in cases:
                s = summary[name][case] = {}
                for mode in ("cold", "warm"):
                    rs = runs[name][case][mode]
                    s[mode] = {
                        k: min(r[k] for r in rs if k in r)
                        for k in (
                            "import_s",
                            "prepare_s",
                            "first_s",
                            "second_s",
                            "first_cpu_s",
                            "second_cpu_s",
                            "process_s",
                        )
                    }
                s["meets_goal"] = s["warm"]["first_s"] <= 1.0 and s["cold"]["first_s"] <= 10.0
        if "baseline" in trees:
            summary["first_call_speedup_vs_baseline"] = {
                c: {
                    m: summary["baseline"][c][m]["first_s"] / summary["current"][c][m]["first_s"]
                    for m in ("cold", "warm")
                }
                for c in cases
            }
        result["summary"] = summary
        result["runs"] = runs
    result["machine"]["load_avg_end"] = os.getloadavg()
    Path(args.out).write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(summary, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

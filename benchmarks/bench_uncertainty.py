"""Speed of the per-frame uncertainty: eq. (19) weights for one frame with 3-6 LEDs.

Measures, after warm-up (compilation excluded, reported separately), the wall time of
``sample_posterior`` (MAP from occjax.geometry.solve + Laplace + adaptive emcee to >= 50 tau + weights)
and of the Laplace-only weights, per LED count. Baseline in the same run: emcee's default
stretch move (``emcee.moves.StretchMove``) run to the same 50-tau criterion, to show what the
Laplace-informed proposal buys. Pin to one core with ``taskset -c 0`` (the script also sets
XLA/BLAS thread counts to 1). Writes JSON to benchmarks/results/bench_uncertainty.json.

    taskset -c 0 python benchmarks/bench_uncertainty.py [--repeats 5] [--out PATH]
"""

from __future__ import annotations

import os

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import sys  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # this checkout's occjax

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import emcee  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import occjax  # noqa: E402,F401
from occjax.geometry.ranging import all_pairs  # noqa: E402
from occjax.uncertainty import ChainWarning, laplace, map_from_solve, sample_posterior  # noqa: E402
from occjax.uncertainty.synthetic import grid_leds, make_truth, noisy_frame  # noqa: E402


def frame(n, seed):
    tr = make_truth([0.15, 0.1, 0.5], 0.05, -0.03, 0.4, 600.0)
    return noisy_frame(jax.random.PRNGKey(seed), tr, grid_leds(n, 0.6, 2.5), sigma_px=2.0)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "bench_uncertainty.json"))
    ap.add_argument("--no-baseline", action="store_true")
    args = ap.parse_args()
    rows = []
    for n in (3, 4, 5, 6):
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ChainWarning)
            sample_posterior(frame(n, 100))
        compile_s = time.perf_counter() - t0
        t_em, t_lap, t_base, steps, steps_b, conv = [], [], [], [], [], []
        for r in range(args.repeats):
            d = frame(n, r)
            t0 = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ChainWarning)
                res = sample_posterior(d, seed=r)
            _ = np.asarray(res.weights)
            t_em.append(time.perf_counter() - t0)
            steps.append(res.n_steps)
            conv.append(res.converged)
            t0 = time.perf_counter()
            m = map_from_solve(d)
            g = laplace(d, m, jnp.asarray(all_pairs(n)))
            np.asarray(g.std("pair_range"))
            t_lap.append(time.perf_counter() - t0)
            if not args.no_baseline:
                t0 = time.perf_counter()
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", ChainWarning)
                    rb = sample_posterior(d, seed=r, moves=emcee.moves.StretchMove(), max_steps=20000)
                t_base.append(time.perf_counter() - t0)
                steps_b.append(rb.n_steps)
        row = dict(
            n_leds=n,
            compile_s=compile_s,
            emcee_weights_s_median=float(np.median(t_em)),
            emcee_weights_s_max=float(np.max(t_em)),
            emcee_steps_median=float(np.median(steps)),
            emcee_converged_fraction=float(np.mean(conv)),
            laplace_weights_s_median=float(np.median(t_lap)),
        )
        if t_base:
            row.update(
                stretch_baseline_s_median=float(np.median(t_base)),
                stretch_baseline_steps_median=float(np.median(steps_b)),
                speedup_vs_stretch=float(np.median(t_base) / np.median(t_em)),
            )
        rows.append(row)
        print(json.dumps(row))
    out = dict(
        benchmark="uncertainty weights per frame",
        target="<= 1 s per frame with 3-6 LEDs on one core",
        machine=platform.platform(),
        processor=platform.processor(),
        cpu_affinity=sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        jax=jax.__version__,
        emcee=emcee.__version__,
        repeats=args.repeats,
        rows=rows,
    )
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

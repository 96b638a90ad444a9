"""emcee coverage on the calibration-study frames, against Laplace and an exact reference.

Same generator as ``occjax study`` (:func:`occjax.study.run.study_coverage`: truth
(0.15, 0.1, 0.5) m, roll/pitch/yaw 0.05/-0.03/0.4 rad, f 600 px, 4 LEDs padded to 9, 2 px
centres, 2 deg gyroscope, 30 px focal prior, emcee frames from ``PRNGKey(seed + 1)``, seed 0),
so the first 100 frames are the ones docs/results.md used to quote. Per frame:

- emcee (:func:`occjax.uncertainty.sample_posterior`, ``start="scan"``, seed = frame index):
  central 68.27 % / 95.45 % sample-quantile intervals, tau, acceptance, split R-hat across
  walkers, wall time;
- Laplace on the same MAP (``mean +- 1 / 2 sigma``);
- the reference posterior (:func:`occjax.uncertainty.importance_posterior`, 40000 draws): its
  weighted-quantile intervals, and the emcee quantiles' offsets from them in reference sds.

Coverage is reported with binomial standard errors ``sqrt(p (1 - p) / n)`` at the nominal p and
exact two-sided binomial p-values. Pin to one core::

    taskset -c 1 python benchmarks/emcee_coverage.py [--frames 1000] [--out PATH]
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

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from scipy import stats  # noqa: E402

import occjax  # noqa: E402,F401
from occjax.study.paper import pad  # noqa: E402
from occjax.uncertainty import ChainWarning, importance_posterior, sample_posterior  # noqa: E402
from occjax.uncertainty.coverage import LEVELS, QUANTITIES, _frames  # noqa: E402
from occjax.uncertainty.synthetic import grid_leds, make_truth  # noqa: E402

P = np.array([0.5 - LEVELS[1] / 2, 0.5 - LEVELS[0] / 2, 0.5 + LEVELS[0] / 2, 0.5 + LEVELS[1] / 2])


def split_rhat(samples, n_walkers):
    """Split-R-hat of (x, y, z, f) treating each walker half as a chain: (4,)."""
    ch = samples.reshape(-1, n_walkers, samples.shape[-1])[:, :, [0, 1, 2, 6]]
    s = ch.shape[0] // 2
    sp = np.concatenate([ch[:s], ch[s : 2 * s]], axis=1)
    n = sp.shape[0]
    B = n * sp.mean(0).var(0, ddof=1)
    W = sp.var(0, ddof=1).mean(0)
    return np.sqrt(((n - 1) / n * W + B / n) / W)


def coverage_rows(hits, label):
    """hits (T, 4, 2) -> rows with fraction, binomial SE and p-value."""
    n = hits.shape[0]
    rows = []
    for j, p in enumerate(LEVELS):
        for i, q in enumerate(QUANTITIES):
            k = int(hits[:, i, j].sum())
            rows.append(
                dict(
                    method=label,
                    quantity=q,
                    level=p,
                    frames=n,
                    cover=k / n,
                    se=float(np.sqrt(p * (1 - p) / n)),
                    z=float((k / n - p) / np.sqrt(p * (1 - p) / n)),
                    pvalue=float(stats.binomtest(k, n, p).pvalue),
                )
            )
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="benchmarks/results/emcee_coverage.json")
    a = ap.parse_args()

    tr = make_truth([0.15, 0.1, 0.5], 0.05, -0.03, 0.4, 600.0)
    leds, mask = pad(grid_leds(4, 0.6, 2.5))
    noise = dict(sigma_px=2.0, sigma_gyro_rad=np.deg2rad(2.0), sigma_f_px=30.0, mask=mask)
    N = a.frames
    frames = _frames(jax.random.PRNGKey(a.seed + 1), tr, jnp.asarray(leds), N, **noise)
    tvec = np.concatenate([np.asarray(tr.C), [float(tr.f)]])
    kz = np.array([stats.norm.ppf(0.5 + p / 2) for p in LEVELS])

    hit = {m: np.zeros((N, 4, 2), bool) for m in ("emcee", "laplace", "reference")}
    shift = np.zeros((N, 4, 4))
    sd_ratio = np.zeros((N, 4))
    tau_max, acc, wall, conv, ess = (np.zeros(N) for _ in range(5))
    rhat = np.zeros((N, 4))
    for t in range(N):
        d = jax.tree_util.tree_map(lambda x, t=t: x[t], frames)
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ChainWarning)
            res = sample_posterior(d, seed=t, start="scan")
        wall[t] = time.perf_counter() - t0
        x = np.column_stack([res.draws["position"], res.draws["focal"]])
        q_mc = np.quantile(x, P, axis=0)
        pm, pc = res.laplace.block("position")
        fm, fc = res.laplace.block("focal")
        zl = np.abs(np.r_[pm, fm] - tvec) / np.sqrt(np.r_[np.diag(pc), np.diag(fc)])
        ref = importance_posterior(d, res.map, res.laplace, seed=10_000 + t)
        q_is, sd_is = ref.quantile(P), ref.std()
        for j in range(2):
            lo, hi = 1 - j, 2 + j  # P index of the interval ends
            hit["emcee"][t, :, j] = (q_mc[lo] <= tvec) & (tvec <= q_mc[hi])
            hit["reference"][t, :, j] = (q_is[lo] <= tvec) & (tvec <= q_is[hi])
            hit["laplace"][t, :, j] = zl <= kz[j]
        shift[t] = (q_mc - q_is) / sd_is
        sd_ratio[t] = x.std(0) / sd_is
        tau_max[t], acc[t], conv[t], ess[t] = res.tau.max(), res.acceptance_fraction, res.converged, ref.ess
        rhat[t] = split_rhat(res.samples, res.n_walkers)
        if t % 100 == 0:
            print(f"{t}/{N} {wall[t]:.2f} s", flush=True)

    rows = []
    for m in ("emcee", "reference", "laplace"):
        rows += coverage_rows(hit[m], m)
        rows += coverage_rows(hit[m][:100], m + " (frames 0-99)")
    miss = ~hit["emcee"][:, 2, 1]
    out = dict(
        frames=N,
        seed=a.seed,
        platform=platform.platform(),
        jax=jax.__version__,
        coverage=rows,
        emcee_time_s=dict(mean=float(wall[1:].mean()), median=float(np.median(wall[1:])), first=float(wall[0])),
        emcee_minus_reference_quantile_sd=dict(
            levels=P.tolist(), mean=shift.mean(0).T.tolist(), rms=np.sqrt((shift**2).mean(0)).T.tolist()
        ),
        sd_ratio_emcee_over_reference=dict(mean=sd_ratio.mean(0).tolist(), se=(sd_ratio.std(0) / np.sqrt(N)).tolist()),
        reference_ess=dict(min=float(ess.min()), median=float(np.median(ess))),
        chains=dict(
            converged_fraction=float(conv.mean()),
            tau_max=dict(median=float(np.median(tau_max)), max=float(tau_max.max())),
            acceptance=dict(min=float(acc.min()), max=float(acc.max())),
            split_rhat_max=rhat.max(0).tolist(),
        ),
        z95_misses=dict(
            emcee=int(miss.sum()),
            also_reference=int((miss & ~hit["reference"][:, 2, 1]).sum()),
            also_laplace=int((miss & ~hit["laplace"][:, 2, 1]).sum()),
            tau_max_mean_miss_vs_hit=[float(tau_max[miss].mean()), float(tau_max[~miss].mean())],
            acceptance_mean_miss_vs_hit=[float(acc[miss].mean()), float(acc[~miss].mean())],
            rhat_z_mean_miss_vs_hit=[float(rhat[miss, 2].mean()), float(rhat[~miss, 2].mean())],
        ),
    )
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(out, indent=1))
    for r in rows:
        if "frames 0-99" in r["method"] and r["method"] != "emcee (frames 0-99)":
            continue
        print(
            f"{r['method']:22s} {r['quantity']} {r['level']:.4f}: {r['cover']:.3f} (SE {r['se']:.3f}, p {r['pvalue']:.2g})"
        )
    print(json.dumps({k: out[k] for k in ("emcee_time_s", "sd_ratio_emcee_over_reference", "chains", "z95_misses")}))


if __name__ == "__main__":
    main()

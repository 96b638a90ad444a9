"""Calibration of the uncertainty: do nominal 68 % / 95 % intervals cover the truth?

Each trial draws a noisy frame of a known pose (:mod:`occjax.uncertainty.synthetic`; the
focal-prior mean and gyroscope reading are drawn around the truth with their nominal sigmas, so
the Gaussian model is exactly right), estimates, and records whether the truth of each scalar
(camera x, y, z, focal f) lies in the central 68.27 % / 95.45 % interval:

- Laplace: ``mean +- 1 sigma`` / ``+- 2 sigma`` around the MAP (vmapped over trials);
- emcee: the 15.87-84.13 % / 2.275-97.725 % sample quantiles.

The observed fraction over ``n`` trials is binomial(n, p) if calibrated; :func:`binomial_ok`
gives the two-sided test used in tests and the study.
"""

from __future__ import annotations

import warnings

import jax
import jax.numpy as jnp
import numpy as np
from scipy import stats

from occjax.compiled import exported_jit
from occjax.geometry.ranging import all_pairs
from occjax.geometry.trilateration import eq19_weights
from occjax.uncertainty.laplace import laplace
from occjax.uncertainty.map import map_estimate
from occjax.uncertainty.mcmc import ChainWarning, sample_posterior
from occjax.uncertainty.synthetic import Truth, noisy_frame

LEVELS = (0.6827, 0.9545)
QUANTITIES = ("x", "y", "z", "f")


def _frames(key, truth, leds, n_trials, **noise):
    keys = jax.random.split(key, n_trials)
    return jax.vmap(lambda k: noisy_frame(k, truth, leds, **noise))(keys)


@exported_jit(name="uncertainty.map_laplace_batch")  # traced once per machine, not per process (occjax.compiled)
def map_laplace_batch(frames, pairs):
    """vmapped MAP + Laplace over stacked frames: returns ``theta (T, 7)``, ``ok (T,)``,
    ``mean (T, 4)`` and ``std (T, 4)`` of (x, y, z, f), and eq. (19) weights ``(T, K)`` of the
    ``pairs`` (Laplace sigmas of |E - C| and E_x, E_y). Shared by coverage and the studies so
    one compilation serves both."""

    def one(d):
        m = map_estimate(d)
        g = laplace(d, m, pairs)
        pm, pc = g.block("position")
        fm, fc = g.block("focal")
        mean = jnp.concatenate([pm, fm])
        std = jnp.sqrt(jnp.concatenate([jnp.diag(pc), jnp.diag(fc)]))
        sd = g.std("pair_range")
        sa = g.std("anchor").reshape(-1, 3)
        w = eq19_weights(sd, sa[:, :2])
        return m.theta, m.ok, mean, std, w

    return jax.vmap(one)(frames)


def laplace_coverage(key, truth: Truth, leds_m, n_trials: int, **noise) -> dict:
    """Coverage of Laplace intervals; returns ``{"hits": (T, 4, 2) bool, "ok": (T,), "z": (T, 4)}``
    (z = (estimate - truth) / sigma)."""
    frames = _frames(key, truth, jnp.asarray(leds_m), n_trials, **noise)
    pairs = jnp.asarray(all_pairs(np.shape(leds_m)[0]))
    _, ok, mean, std, _ = map_laplace_batch(frames, pairs)
    tvec = jnp.concatenate([truth.C, truth.f[None]])
    z = np.asarray((mean - tvec) / std)
    kz = np.array([stats.norm.ppf(0.5 + p / 2) for p in LEVELS])
    hits = np.abs(z)[:, :, None] <= kz
    return {"hits": hits, "ok": np.asarray(ok), "z": z}


def emcee_coverage(key, truth: Truth, leds_m, n_trials: int, *, mcmc_kwargs=None, **noise) -> dict:
    """Coverage of emcee quantile intervals (a Python loop over trials; each runs one chain).

    Returns ``{"hits": (T, 4, 2) bool, "converged": (T,) bool}``."""
    frames = _frames(key, truth, jnp.asarray(leds_m), n_trials, **noise)
    tvec = np.concatenate([np.asarray(truth.C), [float(truth.f)]])
    hits = np.zeros((n_trials, 4, len(LEVELS)), bool)
    conv = np.zeros(n_trials, bool)
    for t in range(n_trials):
        d = jax.tree_util.tree_map(lambda a, t=t: a[t], frames)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ChainWarning)
            res = sample_posterior(d, seed=t, **{"start": "scan", **(mcmc_kwargs or {})})
        x = np.column_stack([res.draws["position"], res.draws["focal"]])
        conv[t] = res.converged
        for j, p in enumerate(LEVELS):
            lo, hi = np.quantile(x, [0.5 - p / 2, 0.5 + p / 2], axis=0)
            hits[t, :, j] = (lo <= tvec) & (tvec <= hi)
    return {"hits": hits, "converged": conv}


def binomial_ok(k: int, n: int, p: float, alpha: float = 1e-3) -> bool:
    """Two-sided exact binomial test: True unless ``k`` of ``n`` is implausible for rate ``p``."""
    return bool(stats.binomtest(int(k), int(n), p).pvalue > alpha)


def summarise(hits) -> dict:
    """Fractions covered per quantity and level: ``{"x": [f68, f95], ...}``."""
    frac = np.asarray(hits).mean(0)
    return {q: [float(frac[i, 0]), float(frac[i, 1])] for i, q in enumerate(QUANTITIES)}

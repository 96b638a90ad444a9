"""Reference posterior of one frame by importance sampling from the Laplace Gaussian.

The posterior has 7 parameters and, at the noise levels met here, is close to the Laplace
Gaussian, so self-normalised importance sampling is a cheap, chain-free check of the sampler:
draw ``theta ~ t_nu(MAP, scale^2 cov_Laplace)`` (heavier tails and wider than the target, so the
weights ``p / q`` stay bounded), weight by ``exp(log_prob - log q)``, and read off weighted
moments and quantiles. Its error is set by the effective sample size ``ESS = (sum w)^2 / sum w^2``
(reported; ~7000 of 40000 draws on the coverage frames) and it has no burn-in, thinning or
autocorrelation to get wrong, which is what makes it a reference for emcee
(:func:`occjax.uncertainty.mcmc.sample_posterior`): ``tests/test_uncertainty_coverage.py`` and
``benchmarks/emcee_coverage.py`` compare the two.
"""

from __future__ import annotations

from dataclasses import dataclass

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from occjax.uncertainty.laplace import Gaussian
from occjax.uncertainty.map import MapResult
from occjax.uncertainty.model import NDIM, Frame, log_prob_batch


@dataclass
class ImportanceResult:
    """Weighted draws ``theta (M, 7)`` (chart of ``R_wc``) with normalised ``weights (M,)``;
    ``ess`` = effective sample size, ``max_weight`` = largest normalised weight."""

    theta: np.ndarray
    weights: np.ndarray
    R_wc: np.ndarray
    ess: float
    max_weight: float

    def xyzf(self) -> np.ndarray:
        """Camera centre and focal length per draw: (M, 4)."""
        return self.theta[:, [0, 1, 2, 6]]

    def mean(self) -> np.ndarray:
        return self.weights @ self.xyzf()

    def std(self) -> np.ndarray:
        x = self.xyzf()
        return np.sqrt(self.weights @ (x - self.weights @ x) ** 2)

    def quantile(self, p) -> np.ndarray:
        """Weighted quantiles of (x, y, z, f): ``(len(p), 4)``."""
        x = self.xyzf()
        return np.stack([weighted_quantile(x[:, j], self.weights, p) for j in range(x.shape[1])], -1)


def weighted_quantile(x, w, p):
    """Quantiles ``p`` of samples ``x (M,)`` with weights ``w (M,)`` (midpoint interpolation)."""
    o = np.argsort(x)
    xs, ws = np.asarray(x)[o], np.asarray(w)[o]
    cw = np.cumsum(ws)
    cw = (cw - 0.5 * ws) / cw[-1]
    return np.interp(p, cw, xs)


def importance_posterior(
    data: Frame,
    map_result: MapResult,
    lap: Gaussian,
    *,
    n_draws: int = 40000,
    nu: float = 4.0,
    scale: float = 1.5,
    seed: int = 0,
) -> ImportanceResult:
    """Importance-sampled posterior around ``map_result`` with the proposal of the module doc
    (``lap`` is its Laplace Gaussian, e.g. ``PosteriorResult.laplace``)."""
    cov = np.asarray(lap.cov_theta, dtype=float)
    if not np.all(np.isfinite(cov)):
        raise ValueError("importance_posterior: the Laplace covariance is singular")
    mean = np.asarray(lap.mean_theta, dtype=float)
    rng = np.random.default_rng(seed)
    L = np.linalg.cholesky(cov * scale**2)
    z = rng.standard_normal((n_draws, NDIM))
    u = z * np.sqrt(nu / rng.chisquare(nu, (n_draws, 1)))
    theta = mean + u @ L.T
    logq = -0.5 * (nu + NDIM) * np.log1p(np.sum(u * u, 1) / nu)
    dc = eqx.tree_at(lambda d: d.R0_wc, data, jnp.asarray(map_result.R_wc))
    lp = np.asarray(log_prob_batch(jnp.asarray(theta), dc))
    lw = lp - logq
    fin = np.isfinite(lw)
    w = np.where(fin, np.exp(lw - np.max(lw[fin])), 0.0)
    w /= w.sum()
    return ImportanceResult(
        theta=theta,
        weights=w,
        R_wc=np.asarray(map_result.R_wc),
        ess=float(1.0 / np.sum(w * w)),
        max_weight=float(w.max()),
    )

"""emcee posterior of one frame, with automatic burn-in/thinning and convergence checks.

The log posterior (:func:`occjax.uncertainty.model.log_prob`) is jitted and vmapped over walkers
(emcee ``vectorize=True``). Walkers start from the Laplace Gaussian around the MAP. A pilot
of ``first_chunk`` (default 200) steps is the burn-in and estimates the integrated
autocorrelation time ``tau`` (``get_autocorr_time(tol=0)``); it is then discarded and a fresh
chain of ``1.2 * min_tau_multiple * max(tau_pilot)`` steps (``min_tau_multiple`` default 50) is
run from its end, extended only if its own ``tau`` says it is still too short (or until
``max_steps``, pilot included). Thinning = ``max(1, min(tau) / 2)``. A kept chain shorter than
``min_tau_multiple * tau`` or with an acceptance fraction outside [0.05, 0.9] raises
:class:`ChainWarning` and sets ``PosteriorResult.converged = False`` with the reason in
``PosteriorResult.warning``.

Why the pilot: stopping a chain the first time its *own* ``tau`` estimate says it is long enough
couples the chain length to the realised spread (a chain that has happened to explore less has a
smaller ``tau`` estimate and stops earlier). On the 1000 calibration-study frames
(``benchmarks/emcee_coverage.py``) that rule gave posterior sds of z and f 0.7 % below the
exact (importance-sampled) ones on average, 3.9 % below on the chains that stopped at the first
check and 1-2.5 % above on the longest; with the length fixed by the pilot the kept samples do
not select their own length.

The default proposal is a mixture of two valid Metropolis-Hastings kernels: 70 % an
independence move drawing from a multivariate Student-t (nu = 10) centred on the MAP with the
Laplace covariance inflated by 1.2^2 (:class:`LaplaceIndependenceMove`, with the exact proposal
density ratio), and 30 % emcee's ``DEMove``, which adapts to whatever shape the ensemble has
(curved, skewed posteriors at long range). Near-Gaussian posteriors then decorrelate in a few
steps (tau ~ 10) instead of ~45 for the stretch or DE moves alone; where the Laplace Gaussian is
poor the acceptance of the independence move drops and the DE part carries the chain (the
autocorrelation check reports it).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from functools import partial

import emcee
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from occjax.geometry.ranging import all_pairs
from occjax.geometry.trilateration import eq19_weights
from occjax.uncertainty.anchors import derived_batch
from occjax.uncertainty.laplace import Gaussian, laplace
from occjax.uncertainty.map import MapResult, map_estimate, map_from_solve
from occjax.uncertainty.model import NDIM, Frame, log_prob_batch


@partial(jax.jit, static_argnums=1)
def _logp_leaves(x, treedef, *leaves):
    return log_prob_batch(x, jax.tree_util.tree_unflatten(treedef, leaves))


class ChainWarning(UserWarning):
    """The emcee chain is too short for its autocorrelation time, or mixes badly."""


@dataclass
class PosteriorResult:
    """emcee posterior of one frame (numpy arrays; metres, pixels, radians).

    ``samples (M, 7)`` are ``theta`` in the chart of ``R_wc`` (the MAP attitude); ``draws`` holds
    the derived quantities per sample (see :func:`occjax.uncertainty.anchors.derived`).
    ``sigma_distance/sigma_x/sigma_y/weights (K,)`` are per LED pair ``pairs (K, 2)`` as defined
    in :mod:`occjax.uncertainty.anchors` (eq. 19); ``led_distance_sigma (N,)`` is the spread of
    the camera->LED distance. ``n_steps`` counts every step per walker (pilot included) and
    ``burn`` the leading steps not kept (the pilot, or ``2 max(tau)`` for a fixed ``n_steps``).
    """

    samples: np.ndarray
    R_wc: np.ndarray
    pairs: np.ndarray
    draws: dict
    position_mean: np.ndarray
    position_cov: np.ndarray
    focal_mean: float
    focal_std: float
    led_distance_sigma: np.ndarray
    sigma_distance: np.ndarray
    sigma_x: np.ndarray
    sigma_y: np.ndarray
    weights: np.ndarray
    acceptance_fraction: float
    tau: np.ndarray
    n_steps: int
    n_walkers: int
    burn: int
    thin: int
    converged: bool
    warning: str | None
    map: MapResult = field(repr=False)
    laplace: Gaussian = field(repr=False)


class LaplaceIndependenceMove(emcee.moves.MHMove):
    """Independence MH proposal ``x' ~ t_nu(mean, scale^2 cov)``; log ratio ``ln q(x) - ln q(x')``."""

    def __init__(self, mean, cov, nu: float = 10.0, scale: float = 1.2):
        self.mean = np.asarray(mean, dtype=float)
        d = self.mean.shape[0]
        self.L = np.linalg.cholesky(np.asarray(cov, dtype=float) * scale**2)
        self.Linv = np.linalg.inv(self.L)
        self.nu = float(nu)
        self.d = d
        super().__init__(self._propose, ndim=d)

    def _logq(self, x):
        z = (x - self.mean) @ self.Linv.T
        return -0.5 * (self.nu + self.d) * np.log1p(np.sum(z * z, -1) / self.nu)

    def _propose(self, coords, random):
        n = coords.shape[0]
        z = random.randn(n, self.d)
        w = np.sqrt(self.nu / random.chisquare(self.nu, size=(n, 1)))
        q = self.mean + (z * w) @ self.L.T
        return q, self._logq(coords) - self._logq(q)


def _default_moves(lap: Gaussian):
    cov = np.asarray(lap.cov_theta)
    if not np.all(np.isfinite(cov)):
        return [(emcee.moves.DEMove(), 0.8), (emcee.moves.DESnookerMove(), 0.2)]
    return [(LaplaceIndependenceMove(lap.mean_theta, cov), 0.7), (emcee.moves.DEMove(), 0.3)]


def _initial_walkers(rng, lap: Gaussian, n_walkers):
    mean = np.asarray(lap.mean_theta)
    cov = np.asarray(lap.cov_theta)
    if not np.all(np.isfinite(cov)):
        cov = np.diag([1e-4, 1e-4, 1e-4, 1e-4, 1e-4, 1e-4, 1.0])
    L = np.linalg.cholesky(cov + 1e-15 * np.eye(NDIM) * np.trace(cov))
    return mean + rng.standard_normal((n_walkers, NDIM)) @ L.T


def sample_posterior(
    data: Frame,
    *,
    pairs=None,
    n_walkers: int = 32,
    min_tau_multiple: float = 50.0,
    max_steps: int = 20000,
    first_chunk: int = 200,
    n_steps: int | None = None,
    seed: int = 0,
    map_result: MapResult | None = None,
    moves=None,
    start: str = "solve",
) -> PosteriorResult:
    """Run emcee on one frame and summarise (see module doc).

    ``n_steps`` fixes the chain length (no adaptive extension; the convergence check still runs).
    ``pairs`` defaults to all LED pairs. ``map_result`` may come from another solver (its
    ``theta``/``R_wc`` start the walkers); otherwise ``start="solve"`` finds the MAP with
    :func:`occjax.geometry.solve.solve_frame` (polished with the per-LED sigmas) and ``start="scan"``
    with the built-in yaw scan (:func:`occjax.uncertainty.map.map_estimate`).
    """
    n = data.obs.n_leds
    pairs = all_pairs(n) if pairs is None else np.asarray(pairs, dtype=np.int32)
    if map_result is None:
        if start not in ("solve", "scan"):
            raise ValueError(f"sample_posterior: start must be 'solve' or 'scan', got {start!r}")
        map_result = map_from_solve(data) if start == "solve" else map_estimate(data)
    if not bool(map_result.ok):
        warnings.warn("MAP did not converge cleanly; posterior may be off-mode", ChainWarning, stacklevel=2)
    dc = eqx.tree_at(lambda d: d.R0_wc, data, map_result.R_wc)
    lap = laplace(data, map_result, jnp.asarray(pairs))
    rng = np.random.default_rng(seed)
    p0 = _initial_walkers(rng, lap, n_walkers)

    # plain jit, not exported_jit: emcee calls it on every step (jax.jit's C++ dispatch is faster);
    # the frame goes to the device once, not on every call
    leaves, treedef = jax.tree_util.tree_flatten(jax.device_put(dc))

    def logp(x):
        return np.asarray(_logp_leaves(jnp.asarray(x), treedef, *leaves))

    sampler = emcee.EnsembleSampler(
        n_walkers, NDIM, logp, vectorize=True, moves=moves if moves is not None else _default_moves(lap)
    )
    state = emcee.State(p0, random_state=np.random.RandomState(seed).get_state())
    pilot = 0
    if n_steps is not None:
        sampler.run_mcmc(state, n_steps, progress=False)
    else:
        # pilot: burn-in + tau estimate, then discarded (see module doc)
        pilot = int(min(first_chunk, max_steps // 2))
        state = sampler.run_mcmc(state, pilot, progress=False)
        tau0 = np.asarray(sampler.get_autocorr_time(tol=0))
        tau0 = np.max(tau0) if np.all(np.isfinite(tau0)) else pilot / 10
        sampler.reset()
        chunk = int(min(max(np.ceil(1.2 * min_tau_multiple * tau0), 100), max_steps - pilot))
        while True:
            state = sampler.run_mcmc(state, chunk, progress=False)
            tau = sampler.get_autocorr_time(tol=0)
            done = sampler.iteration >= min_tau_multiple * np.max(tau)
            if done or pilot + sampler.iteration >= max_steps:
                break
            need = int(np.ceil(min_tau_multiple * np.max(tau) * 1.1)) - sampler.iteration
            chunk = int(min(max(need, 100), max_steps - pilot - sampler.iteration))
    tau = np.asarray(sampler.get_autocorr_time(tol=0))
    steps = sampler.iteration  # kept chain (after the pilot, if any)
    af = float(np.mean(sampler.acceptance_fraction))
    problems = []
    if not np.all(np.isfinite(tau)):
        problems.append("autocorrelation time is not finite")
    elif steps < min_tau_multiple * np.max(tau):
        problems.append(
            f"chain too short: {steps} steps < {min_tau_multiple:g} x tau_max = {min_tau_multiple * np.max(tau):.0f}"
        )
    if not 0.05 <= af <= 0.9:
        problems.append(f"mean acceptance fraction {af:.3f} outside [0.05, 0.9]")
    msg = "; ".join(problems) or None
    if msg:
        warnings.warn(f"emcee: {msg}", ChainWarning, stacklevel=2)
    tmax = np.max(tau) if np.all(np.isfinite(tau)) else steps / 10
    tmin = np.min(tau) if np.all(np.isfinite(tau)) else 1.0
    burn = 0 if pilot else int(min(np.ceil(2 * tmax), steps // 2))
    thin = max(1, int(0.5 * tmin))
    flat = sampler.get_chain(discard=burn, thin=thin, flat=True)
    draws = {k: np.asarray(v) for k, v in derived_batch(jnp.asarray(flat), dc, jnp.asarray(pairs)).items()}
    sd = draws["pair_range"].std(0)
    sx = draws["anchor"][..., 0].std(0)
    sy = draws["anchor"][..., 1].std(0)
    return PosteriorResult(
        samples=flat,
        R_wc=np.asarray(map_result.R_wc),
        pairs=pairs,
        draws=draws,
        position_mean=draws["position"].mean(0),
        position_cov=np.cov(draws["position"].T),
        focal_mean=float(draws["focal"].mean()),
        focal_std=float(draws["focal"].std()),
        led_distance_sigma=draws["led_distance"].std(0),
        sigma_distance=sd,
        sigma_x=sx,
        sigma_y=sy,
        weights=np.asarray(eq19_weights(sd, np.stack([sx, sy], -1))),
        acceptance_fraction=af,
        tau=tau,
        n_steps=int(pilot + steps),
        n_walkers=n_walkers,
        burn=int(pilot + burn),
        thin=thin,
        converged=msg is None,
        warning=msg,
        map=map_result,
        laplace=lap,
    )

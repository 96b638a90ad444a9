"""MAP start for the posterior: yaw scan + linear camera centre, then Levenberg-Marquardt.

Small on purpose (the project's joint solver lives in :mod:`occjax.geometry.solve`); this one is pure JAX
so it can be ``vmap``-ed over Monte Carlo trials and differentiated.

Initialisation: with roll/pitch from the gyroscope and the prior focal length, the ray
directions ``d_i`` of the LED centres are known up to yaw; for each yaw in a grid the camera
centre minimising the distance to the lines ``P_i + t d_i`` is linear
(``sum_i (I - d_i d_i^T) (C - P_i) = 0``); the yaw with the smallest whitened cost (LEDs behind
the camera penalised) starts LM.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import optimistix as optx

from occjax import geometry as geo
from occjax.compiled import exported_jit
from occjax.geometry.crlb import inverse_information
from occjax.uncertainty.model import Frame, recentre, residuals


class MapResult(eqx.Module):
    """MAP estimate. ``theta (7,)`` with ``omega = 0`` about ``R_wc (3, 3)``; ``cost`` is
    ``0.5 |r|^2``; ``ok`` True when LM converged to a finite point with all LEDs in front."""

    theta: jax.Array
    R_wc: jax.Array
    cost: jax.Array
    ok: jax.Array
    steps: jax.Array


def _init_centre(data: Frame, R_wc, f):
    xn = geo.normalised_rays(data.obs.uv_px, data.camera.with_focal(f))
    d = jnp.concatenate([xn, jnp.ones_like(xn[:, :1])], -1) @ R_wc.T
    d = d / jnp.linalg.norm(d, axis=-1, keepdims=True)
    M = jnp.eye(3) - d[:, :, None] * d[:, None, :]
    M = M * data.obs.mask[:, None, None]
    A = jnp.sum(M, 0)
    b = jnp.sum(M @ data.obs.leds_m[:, :, None], 0)[:, 0]
    return jnp.linalg.solve(A + 1e-12 * jnp.eye(3), b)


def initial_guess(data: Frame, n_yaw: int = 36):
    """``(theta0 (7,), R0_wc (3, 3))`` from the yaw scan (see module doc)."""
    f0 = data.obs.focal_prior_px
    yaws = jnp.linspace(-jnp.pi, jnp.pi, n_yaw, endpoint=False)
    g = jnp.where(jnp.isfinite(data.obs.imu_sigma_rad), data.obs.imu_rp_rad, 0.0)

    def cand(yaw):
        R = geo.attitude_to_R_wc(g[0], g[1], yaw)
        C = _init_centre(data, R, f0)
        th = jnp.concatenate([C, jnp.zeros(3), f0[None]])
        r = residuals(th, eqx.tree_at(lambda d: d.R0_wc, data, R))
        z = ((data.obs.leds_m - C) @ R)[:, 2]
        cost = jnp.sum(r * r) + 1e12 * jnp.sum((z <= 0) & data.obs.mask)
        return th, R, jnp.where(jnp.isfinite(cost), cost, jnp.inf)

    ths, Rs, costs = jax.vmap(cand)(yaws)
    k = jnp.argmin(costs)
    return ths[k], Rs[k]


def _fn(theta, data):
    return residuals(theta, data)


@exported_jit(static_argnames=("max_steps",), name="uncertainty.map_estimate")  # traced once per machine
def map_estimate(data: Frame, theta0=None, R0_wc=None, max_steps: int = 200) -> MapResult:
    """MAP of the frame posterior. Without ``theta0`` uses :func:`initial_guess`.

    ``theta0`` is interpreted in the chart of ``R0_wc`` (default ``data.R0_wc``).
    """
    if theta0 is None:
        theta0, R0 = initial_guess(data)
    else:
        R0 = data.R0_wc if R0_wc is None else R0_wc
    d0 = eqx.tree_at(lambda d: d.R0_wc, data, R0)
    solver = optx.LevenbergMarquardt(rtol=1e-10, atol=1e-10)
    sol = optx.least_squares(_fn, solver, theta0, args=d0, max_steps=max_steps, throw=False)
    theta, R = recentre(sol.value, R0)
    d1 = eqx.tree_at(lambda d: d.R0_wc, data, R)
    r = residuals(theta, d1)
    z = (data.obs.leds_m - theta[:3]) @ R
    in_front = jnp.all((z[:, 2] > 0) | ~data.obs.mask)
    # converged: LM says so, or (vmapped LM can run on at a converged point until max_steps) the
    # gradient J^T r is negligible in the whitened, step-scaled sense
    J = jax.jacfwd(residuals)(theta, d1)
    # one eigendecomposition (lstsq + pinv, two batched SVDs, hung XLA's CPU thread pool on the second
    # call of a 300-frame vmap with jaxlib 0.10.2)
    cov, _ = inverse_information(J)
    step = cov @ (J.T @ r)  # the Gauss-Newton step that is left, in units of its standard deviation below
    stationary = jnp.max(jnp.abs(step) / (jnp.sqrt(jnp.diag(cov)) + 1e-300)) < 1e-3
    converged = (sol.result == optx.RESULTS.successful) | stationary
    ok = converged & jnp.all(jnp.isfinite(theta)) & in_front & (theta[6] > 0)
    return MapResult(theta=theta, R_wc=R, cost=0.5 * jnp.sum(r * r), ok=ok, steps=sol.stats["num_steps"])


@exported_jit(name="uncertainty.map.start_at")
def _start_at(rvec, position_m, focal_px):
    """(R_wc (3, 3), theta (7,)) of a solver's pose: the chart's origin and its start."""
    return geo.so3_exp(rvec).T, jnp.concatenate([position_m, jnp.zeros(3), jnp.asarray(focal_px)[None]])


def map_from_solve(data: Frame) -> MapResult:
    """MAP started from the project's joint solver :class:`occjax.geometry.solve.JointSolver` (the
    same observations and camera, focal started at the prior mean), polished here in the chart
    of the posterior. Falls back to :func:`initial_guess` when the solver reports a non-ok status."""
    from occjax.geometry.solve import JointSolver

    start = data.camera.with_focal(data.obs.focal_prior_px)
    sol = JointSolver(estimate_focal=True, focal_init="given").solve(data.obs, start)
    if int(sol.status) != geo.Status.ok:
        return map_estimate(data)
    R_wc, theta0 = _start_at(sol.rvec, sol.position_m, sol.focal_px)
    polished = map_estimate(data, theta0, R_wc)
    return polished if bool(polished.ok) else map_estimate(data)

"""Levenberg-Marquardt with Marquardt's diagonal scaling on the normal equations, as an optimistix
least-squares solver (``optx.least_squares(fn, Marquardt(), y0, ...)``).

For small dense problems (a frame's 6-9 pose/intrinsic parameters): each step forms ``J^T J`` and
``J^T r`` (k x k), solves ``(J^T J + lam diag(J^T J)) step = -J^T r`` directly, and keeps the
residual and Jacobian of the accepted point in its state (one Jacobian per step; the final ones
are ``state.residual`` / ``state.jac``). The damping falls 10x on an accepted step (Gauss-Newton
like near the optimum) and rises 10x on a rejected one. It stops when the relative step is below
``rtol``, the cost stopped decreasing (relative 1e-14), or the gradient is orthogonal to every
Jacobian column (cosine < 1e-9). Compared with ``optx.LevenbergMarquardt`` it evaluates one
Jacobian per step and solves the normal equations instead of a QR/trust-region subproblem: about
half the iterations and 2-3x the throughput on the joint solver's problems
(``benchmarks/bench_solve.py``). Gradients through a solve use optimistix's implicit adjoint.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import optimistix as optx
from jaxtyping import Array, Bool, Float


class MarquardtState(eqx.Module):
    residual: Float[Array, " m"]  # at the accepted point
    jac: Float[Array, "m k"]  # at the accepted point
    cost: Float[Array, ""]
    lam: Float[Array, ""]
    done: Bool[Array, ""]


def _residual(fn, y, args):
    return fn(y, args)[0]


class Marquardt(optx.AbstractLeastSquaresSolver):
    """Dense Levenberg-Marquardt (see the module doc). ``y`` must be a 1-D array."""

    rtol: float = 1e-8
    atol: float = 1e-8  # unused (the step test is relative); kept for the optimistix interface
    norm: Callable = optx.two_norm  # unused, as atol
    lam0: float = 1e-6

    def init(self, fn, y, args, options, f_struct, aux_struct, tags) -> MarquardtState:
        r = _residual(fn, y, args)
        J = jax.jacfwd(lambda z: _residual(fn, z, args))(y)
        return MarquardtState(r, J, jnp.sum(r * r), jnp.asarray(self.lam0, y.dtype), jnp.asarray(False))

    def step(self, fn, y, args, options, state: MarquardtState, tags) -> tuple[Array, MarquardtState, Any]:
        r, J, cost, lam = state.residual, state.jac, state.cost, state.lam
        H = J.T @ J
        g = J.T @ r
        D = jnp.diag(H) + 1e-12 * jnp.max(jnp.diag(H))
        step = jnp.linalg.solve(H + lam * jnp.diag(D), -g)
        y_new = y + step
        r_new, aux = fn(y_new, args)
        J_new = jax.jacfwd(lambda z: _residual(fn, z, args))(y_new)
        c_new = jnp.sum(r_new * r_new)
        acc = jnp.isfinite(c_new) & (c_new <= cost)
        small = jnp.sqrt(jnp.sum(step**2)) <= self.rtol * (jnp.sqrt(jnp.sum(y**2)) + self.rtol)
        gcos = jnp.max(jnp.abs(g) / jnp.sqrt(D * jnp.maximum(cost, 1e-300)))
        done = (small | (acc & (cost - c_new <= 1e-14 * cost)) | (gcos < 1e-9)) & jnp.isfinite(cost)
        sel = lambda a, b: jnp.where(acc, a, b)
        lam = jnp.clip(jnp.where(acc, lam * 0.1, lam * 10.0), 1e-12, 1e9)
        new = MarquardtState(sel(r_new, r), sel(J_new, J), sel(c_new, cost), lam, done)
        return sel(y_new, y), new, aux

    def terminate(self, fn, y, args, options, state: MarquardtState, tags):
        return state.done, optx.RESULTS.successful

    def postprocess(self, fn, y, aux, args, options, state, tags, result):
        return y, aux, {}

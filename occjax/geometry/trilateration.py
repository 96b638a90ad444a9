"""Trilateration from anchors and ranges (Le & Jang 2019, eq. 16-19) plus a nonlinear refinement.

Linear form (eq. 17): subtracting the circle/sphere equation of the reference anchor n from the
others, row i is ``2 (L_n - L_i) . x = r_i^2 - r_n^2 - |L_i|^2 + |L_n|^2``; eq. (18) solves it by
least squares and eq. (19) multiplies row i by ``w_i``. Reading of the garbled eq. (19):
``w_i = 1 / sqrt(sigma_d,i^2 + sigma_x,i^2 + sigma_y,i^2)`` (a 1/sigma factor on a residual row,
i.e. inverse-variance weights in the squared cost; sigma_z is added in 3D).

Every function takes one problem; ``jax.vmap`` for batches. Anchors that are masked out get zero
rows. The reference anchor is the last valid one. Status codes (int32): :class:`occjax.geometry.status.Status`
(``too_few_anchors``, ``degenerate_geometry``, ``not_converged``, ``nonfinite``).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import optimistix as optx

from occjax.geometry.status import Status

MAX_COND = 1e8


class TrilaterationResult(NamedTuple):
    position: jnp.ndarray  # (D,) m
    status: jnp.ndarray  # int32 Status code
    cond: jnp.ndarray  # condition number of the weighted design matrix A (eq. 17/19)
    rms_range_m: jnp.ndarray  # RMS of |x - L_i| - r_i over valid anchors


def eq19_weights(sigma_distance, sigma_xyz):
    """Eq. (19): w_i = 1 / sqrt(sigma_d,i^2 + sum_k sigma_k,i^2). (n,), (n, D) -> (n,)."""
    return 1.0 / jnp.sqrt(sigma_distance**2 + jnp.sum(sigma_xyz**2, -1))


def _prepare(anchors, ranges, mask, weights):
    anchors = jnp.asarray(anchors, jnp.float64)
    n, D = anchors.shape
    ranges = jnp.asarray(ranges, jnp.float64)
    mask = jnp.ones(n, bool) if mask is None else jnp.asarray(mask, bool)
    mask = mask & jnp.isfinite(ranges) & jnp.all(jnp.isfinite(anchors), -1)
    w = jnp.ones(n) if weights is None else jnp.asarray(weights, jnp.float64)
    w = jnp.where(mask, w, 0.0)
    return anchors, jnp.where(mask, ranges, 0.0), mask, w, n, D


def linear_system(anchors, ranges, mask=None, weights=None):
    """Eq. (17)/(19): weighted rows (A (n, D), b (n,)) relative to the last valid anchor.

    The reference anchor's own row is zero, as are masked rows.
    """
    anchors, ranges, mask, w, n, D = _prepare(anchors, ranges, mask, weights)
    ref = jnp.max(jnp.where(mask, jnp.arange(n), -1))
    ref = jnp.maximum(ref, 0)
    Ln, rn = anchors[ref], ranges[ref]
    A = 2.0 * (Ln[None, :] - anchors)
    b = ranges**2 - rn**2 - jnp.sum(anchors**2, -1) + jnp.sum(Ln**2)
    keep = mask & (jnp.arange(n) != ref)
    A = jnp.where(keep[:, None], A * w[:, None], 0.0)
    b = jnp.where(keep, b * w, 0.0)
    return A, b, mask


def _lstsq(A, b):
    """(A^T A)^-1 A^T b (eq. 18) via SVD with rank guard; returns x, cond."""
    U, s, Vt = jnp.linalg.svd(A, full_matrices=False)
    cond = jnp.where(s[-1] > 0, s[0] / jnp.where(s[-1] > 0, s[-1], 1.0), jnp.inf)
    sinv = jnp.where(s > s[0] * 1e-14, 1.0 / jnp.where(s > 0, s, 1.0), 0.0)
    return Vt.T @ (sinv * (U.T @ b)), cond


def _rms(x, anchors, ranges, mask):
    res = jnp.sqrt(jnp.sum((anchors - x) ** 2, -1)) - ranges
    return jnp.sqrt(jnp.sum(jnp.where(mask, res**2, 0.0)) / jnp.maximum(jnp.sum(mask), 1))


def trilaterate_linear(anchors, ranges, mask=None, weights=None):
    """Eq. (16)-(19) in D = anchors.shape[1] dimensions (2D needs >= 3 anchors, 3D >= 4).

    anchors (n, D) m, ranges (n,) m, mask (n,) bool, weights (n,) (eq. 19 w_i; None: eq. 18).
    """
    anchors_, ranges_, mask_, _, n, D = _prepare(anchors, ranges, mask, weights)
    A, b, mask_ = linear_system(anchors, ranges, mask, weights)
    x, cond = _lstsq(A, b)
    n_valid = jnp.sum(mask_)
    status = jnp.where(
        n_valid < D + 1, Status.too_few_anchors, jnp.where(cond > MAX_COND, Status.degenerate_geometry, Status.ok)
    )
    status = jnp.where((status == Status.ok) & ~jnp.all(jnp.isfinite(x)), Status.nonfinite, status).astype(jnp.int32)
    return TrilaterationResult(x, status, cond, _rms(x, anchors_, ranges_, mask_))


def _range_residuals(x, args):
    anchors, ranges, w = args
    diff = anchors - x
    sq = jnp.sum(diff * diff, -1)
    dist = jnp.sqrt(jnp.where(sq > 0, sq, 1.0)) * (sq > 0)
    return w * (dist - ranges)


_LM = optx.LevenbergMarquardt(rtol=1e-10, atol=1e-12)


def trilaterate_refine(anchors, ranges, mask=None, weights=None, x0=None, max_steps=64):
    """Nonlinear least squares sum_i w_i^2 (|x - L_i| - r_i)^2 with optimistix LM.

    Starts from ``x0`` or the linear solution (eq. 18/19). Same inputs/outputs as
    :func:`trilaterate_linear`; status ``not_converged`` if LM did not converge.
    """
    lin = trilaterate_linear(anchors, ranges, mask, weights)
    anchors_, ranges_, mask_, w, n, D = _prepare(anchors, ranges, mask, weights)
    y0 = lin.position if x0 is None else jnp.asarray(x0, jnp.float64)
    y0 = jax.lax.stop_gradient(jnp.where(jnp.isfinite(y0), y0, 0.0))
    sol = optx.least_squares(_range_residuals, _LM, y0, args=(anchors_, ranges_, w), max_steps=max_steps, throw=False)
    x = sol.value
    ok = sol.result == optx.RESULTS.successful
    status = jnp.where(lin.status != Status.ok, lin.status, jnp.where(ok, Status.ok, Status.not_converged))
    status = jnp.where((status == Status.ok) & ~jnp.all(jnp.isfinite(x)), Status.nonfinite, status).astype(jnp.int32)
    return TrilaterationResult(x, status, lin.cond, _rms(x, anchors_, ranges_, mask_))

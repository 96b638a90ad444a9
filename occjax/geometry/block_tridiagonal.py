"""Symmetric positive-definite systems of a recording: block-tridiagonal in the frames' poses, plus
an arrow of parameters every frame shares (IMU bias, focal length).

The information matrix of :mod:`occjax.geometry.recording` is

    [ A    W ]      A = tridiag(B_{i-1}^T, D_i, B_i)   (F blocks of p x p: frame i couples to i + 1)
    [ W^T  V ]      W (F p x k): frames to the k shared parameters, V (k x k)

``A = L L^T`` by the block Cholesky recursion (``L`` block lower-bidiagonal, diagonal blocks
``L_i``, sub-diagonal ``M_i = L_{i,i-1}``):

    M_i = B_{i-1}^T L_{i-1}^{-T},   L_i L_i^T = D_i - M_i M_i^T,

a ``lax.scan`` over the frames (O(F p^3)); the shared parameters are eliminated by the Schur
complement ``S = V - W^T A^{-1} W``. The marginal covariances are the blocks of the inverse:
with ``Sigma = A^{-1}`` (derivation in docs/recording-model.md)

    Sigma_ii = L_i^{-T} (I + M_{i+1}^T Sigma_{i+1,i+1} M_{i+1}) L_i^{-1},
    Sigma_{i,i+1} = -L_i^{-T} M_{i+1}^T Sigma_{i+1,i+1}          (a backward scan)

and, with ``G = A^{-1} W``: cov(x_i) = Sigma_ii + G_i S^{-1} G_i^T, cov(x_i, theta) = -G_i S^{-1},
cov(theta) = S^{-1}. Shapes: D, B (F, p, p) (B[F-1] unused), W (F, p, k), V (k, k); right-hand
sides (F, p, r).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl


class Factor(NamedTuple):
    """Block Cholesky factor of the tridiagonal part: L (F, p, p) diagonal blocks (lower), M (F, p, p)
    sub-diagonal blocks (M[0] = 0)."""

    L: jnp.ndarray
    M: jnp.ndarray


def _tri_lower(L, b):
    return jsl.solve_triangular(L, b, lower=True)


def _tri_upper_t(L, b):
    """L^-T b for lower-triangular L."""
    return jsl.solve_triangular(L, b, lower=True, trans="T")


def cholesky(D, B) -> Factor:
    """Block Cholesky of tridiag(B^T, D, B). D, B (F, p, p). A block that is not positive definite
    gives NaN in that block and every later one."""
    p = D.shape[-1]

    def step(L_prev, inp):
        D_i, B_prev = inp
        M_i = _tri_lower(L_prev, B_prev).T  # B_{i-1}^T L_{i-1}^{-T}
        L_i = jnp.linalg.cholesky(D_i - M_i @ M_i.T)
        return L_i, (L_i, M_i)

    L0 = jnp.linalg.cholesky(D[0])
    if D.shape[0] == 1:
        return Factor(L0[None], jnp.zeros((1, p, p), D.dtype))
    _, (L, M) = jax.lax.scan(step, L0, (D[1:], B[:-1]))
    return Factor(jnp.concatenate([L0[None], L]), jnp.concatenate([jnp.zeros((1, p, p), D.dtype), M]))


def solve(fac: Factor, b):
    """A^{-1} b for right-hand sides b (F, p, r) (forward, then backward substitution)."""
    L, M = fac

    def fwd(y_prev, inp):
        L_i, M_i, b_i = inp
        y = _tri_lower(L_i, b_i - M_i @ y_prev)
        return y, y

    y0 = _tri_lower(L[0], b[0])
    _, ys = jax.lax.scan(fwd, y0, (L[1:], M[1:], b[1:]))
    y = jnp.concatenate([y0[None], ys])

    def bwd(z_next, inp):
        L_i, M_next, y_i = inp
        z = _tri_upper_t(L_i, y_i - M_next.T @ z_next)
        return z, z

    zF = _tri_upper_t(L[-1], y[-1])
    _, zs = jax.lax.scan(bwd, zF, (L[:-1], M[1:], y[:-1]), reverse=True)
    return jnp.concatenate([zs, zF[None]])


class ArrowSolution(NamedTuple):
    """Solution of the arrow system and what its covariances need: dx (F, p), dtheta (k,),
    the factor of A, G = A^{-1} W (F, p, k) and the Schur complement S (k, k)."""

    dx: jnp.ndarray
    dtheta: jnp.ndarray
    factor: Factor
    G: jnp.ndarray
    S: jnp.ndarray


def solve_arrow(D, B, W, V, g_x, g_theta) -> ArrowSolution:
    """Solve [[A, W], [W^T, V]] [dx; dtheta] = [g_x; g_theta]. g_x (F, p), g_theta (k,)."""
    fac = cholesky(D, B)
    k = V.shape[0]
    rhs = jnp.concatenate([W, g_x[..., None]], -1)  # (F, p, k + 1)
    sol = solve(fac, rhs)
    G, y = sol[..., :k], sol[..., k]
    S = V - jnp.einsum("fpi,fpj->ij", W, G)
    dtheta = jnp.linalg.solve(S, g_theta - jnp.einsum("fpi,fp->i", W, y))
    dx = y - jnp.einsum("fpk,k->fp", G, dtheta)
    return ArrowSolution(dx, dtheta, fac, G, S)


def diagonal_of_inverse(fac: Factor):
    """(Sigma_ii (F, p, p), Sigma_{i,i+1} (F, p, p)) of A^{-1} (the last cross block is zero)."""
    L, M = fac
    p = L.shape[-1]
    eye = jnp.eye(p, dtype=L.dtype)

    def inv_lower(L_i):
        return _tri_lower(L_i, eye)

    def step(S_next, inp):
        L_i, M_next = inp
        Li = inv_lower(L_i)
        S_i = Li.T @ (eye + M_next.T @ S_next @ M_next) @ Li
        C_i = -Li.T @ M_next.T @ S_next  # Sigma_{i, i+1}
        return S_i, (S_i, C_i)

    LF = inv_lower(L[-1])
    SF = LF.T @ LF
    if L.shape[0] == 1:
        return SF[None], jnp.zeros((1, p, p), L.dtype)
    _, (Ss, Cs) = jax.lax.scan(step, SF, (L[:-1], M[1:]), reverse=True)
    return jnp.concatenate([Ss, SF[None]]), jnp.concatenate([Cs, jnp.zeros((1, p, p), L.dtype)])


class MarginalCovariance(NamedTuple):
    """Blocks of the full inverse: x (F, p, p) per frame, x_next (F, p, p) cov(x_i, x_{i+1}),
    x_theta (F, p, k) cov(x_i, theta), theta (k, k)."""

    x: jnp.ndarray
    x_next: jnp.ndarray
    x_theta: jnp.ndarray
    theta: jnp.ndarray


def marginal_covariance(sol: ArrowSolution) -> MarginalCovariance:
    """Covariance blocks of the arrow system's inverse (see the module docstring)."""
    Sxx, Sxn = diagonal_of_inverse(sol.factor)
    Sinv = jnp.linalg.inv(sol.S)
    G = sol.G
    GS = jnp.einsum("fpk,kl->fpl", G, Sinv)
    cov_x = Sxx + jnp.einsum("fpl,fql->fpq", GS, G)
    G_next = jnp.concatenate([G[1:], jnp.zeros_like(G[:1])])
    cov_xn = Sxn + jnp.einsum("fpl,fql->fpq", GS, G_next)
    return MarginalCovariance(cov_x, cov_xn, -GS, Sinv)

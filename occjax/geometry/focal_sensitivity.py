"""How a fix moves with a fixed focal length, without re-solving it: ``dC/df`` and the frame's own
measurement of f, from derivatives at the solution.

Joint (ML) fixes: the pose ``theta*(f)`` minimises ``L(theta, f) = |r(theta, f)|^2 / 2`` (the
whitened residuals of :func:`occjax.geometry.check.fix_residuals`, LEDs and IMU). At the optimum
``dL/dtheta = 0`` for every f, so by the implicit function theorem

    d theta* / d f = -(d2L/dtheta2)^-1 d2L/(dtheta df)

with ``d2L/dtheta2 = J_t^T J_t + sum_i r_i d2r_i/dtheta2`` (Gauss-Newton: the first term alone,
``-(J_t^T J_t)^-1 J_t^T dr/df``). ``theta`` is the local pose chart of
:func:`occjax.geometry.check.perturb` (rotation, camera centre), so ``dC/df`` is the centre part.
Both forms are returned; the exact (Newton) one equals a central difference of re-solved fixes to
O(h^2) at a converged optimum (tests/test_focal_sensitivity.py), Gauss-Newton differs by the
residual-curvature term (small where the residuals are noise).

The frame's own measurement of f (``s_image``, px): the Laplace sigma of f with f freed,
``sqrt([(J^T J)^-1]_ff)`` with J over (pose, f), linearised at the fixed-focal solution (the
free-focal solve linearises at its own optimum; the same to first order). Infinite where the
frame cannot estimate f: fewer observations than 7 parameters, or an information matrix that is
singular (condition >= :data:`occjax.geometry.solve.MAX_COND`, e.g. f / depth of a level camera).

Position-only fixes (the paper's pipeline): the position is a closed-form function of f (ranging
and trilateration; the lens' undistortion uses f too), so ``dC/df`` is its forward-mode
derivative (``jax.jacfwd``), defined wherever the pipeline is differentiable; NaN where it is not
(a clipped horizontal range, a failed trilateration). ``s_image`` is taken at the attitude the
model check fits at that position (:func:`occjax.geometry.check.attitude_given_position`).

Shapes: F frames, N LED slots; everything float64, batched with ``vmap`` in chunks of
:data:`occjax.geometry.check.CHUNK`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from occjax.compiled import exported_jit
from occjax.geometry.camera import NoDistortion, pinhole, undistort
from occjax.geometry.check import (
    CHUNK,
    Pose,
    _attitudes,
    _chunk,
    _chunk_obs,
    _finite_fixes,
    _rotations,
    fix_residuals,
)
from occjax.geometry.crlb import inverse_information
from occjax.geometry.observations import Observations
from occjax.geometry.rotation import so3_exp
from occjax.geometry.solve import MAX_COND

N_FREE = 7  # pose (6) + focal length: the free-focal solve's parameters


def _residual_fn(pose: Pose, obs: Observations):
    """z = [rotation (3) rad, centre (3) m, f px] -> whitened residuals (2N + 3,)."""

    def fn(z):
        p = Pose(so3_exp(z[:3]) @ pose.R_cw, pose.C + z[3:6], z[6], pose.cx, pose.cy, pose.distortion)
        return fix_residuals(p, obs)

    return fn


def pose_sensitivity(pose: Pose, obs: Observations):
    """One joint fix at its fixed focal ``pose.focal_px``: (g (3,) m/px exact dC/df, g_gn (3,) m/px
    Gauss-Newton dC/df, s_image () px). NaN g where the pose block of the Hessian is singular."""
    fn = _residual_fn(pose, obs)
    z0 = jnp.concatenate([jnp.zeros(6), jnp.asarray(pose.focal_px, jnp.float64)[None]])
    J = jax.jacfwd(fn)(z0)  # (m, 7)
    H = jax.hessian(lambda z: 0.5 * jnp.sum(fn(z) ** 2))(z0)  # (7, 7)
    Jt, Jf = J[:, :6], J[:, 6]
    finite = lambda x: jnp.where(jnp.all(jnp.isfinite(x)), x, jnp.nan)
    g = finite(-jnp.linalg.solve(H[:6, :6], H[:6, 6])[3:6])
    g_gn = finite(-jnp.linalg.lstsq(Jt, Jf)[0][3:6])
    cov, cond = inverse_information(J)
    n_obs = 2 * jnp.sum(obs.mask) + 2 * jnp.isfinite(obs.imu_sigma_rad)
    measured = (jnp.sum(obs.mask) >= 3) & (n_obs >= N_FREE) & (cond < MAX_COND) & (cov[6, 6] > 0)
    s_image = jnp.where(measured, jnp.sqrt(jnp.where(measured, cov[6, 6], 1.0)), jnp.inf)
    return g, g_gn, s_image


@exported_jit(name="geometry.focal_sensitivity.pose_batch")
def _pose_batch(pose: Pose, obs: Observations):
    return jax.vmap(pose_sensitivity, in_axes=(Pose(0, 0, 0, 0, 0, None), 0))(pose, obs)


def _paper_position(f, P, W, M, roll, pitch, cx, cy, variant, distortion):
    """The paper pipeline's position (3,) at focal f (its pixels undistorted with f where the lens has distortion)."""
    from occjax.geometry.paper_pipeline import _details_impl

    if not isinstance(distortion, NoDistortion):
        P = jnp.where(M[:, None], undistort(P, pinhole(f, cx, cy, distortion=distortion)), P)
    return _details_impl(P, W, M, f, roll, pitch, cx, cy, None, 1.0, variant)[0].position_m


@exported_jit(static_argnames=("variant",), name="geometry.focal_sensitivity.paper_batch")
def _paper_batch(P, W, M, f, roll, pitch, cx, cy, distortion, variant="paper"):
    d = jax.jacfwd(_paper_position)
    return jax.vmap(lambda *a: d(*a, variant, distortion))(f, P, W, M, roll, pitch, cx, cy)


def focal_sensitivity(
    position, rvec, focal_px, cx, cy, obs: Observations, distortion=NoDistortion(), paper=None
) -> dict:
    """F fixes at their fixed focal length (numpy in and out).

    position (F, 3) m, rvec (F, 3) world->camera (None: position-only fixes, then ``paper`` =
    {"points" (F, N, 2) px, "imu_rp" (F, 2) rad, "variant"} says how the position was computed),
    focal_px, cx, cy (F,) or scalars px; obs: the observations each fix used (LEDs, IMU; no focal
    prior). Returns {"g" (F, 3) m/px: dC/df (NaN where undefined or the fix is not finite),
    "g_gauss_newton" (F, 3) (joint fixes; NaN for position-only ones), "s_image" (F,) px (inf:
    the image does not measure f)}."""
    pos, rv, fpx, x0, y0, finite = _finite_fixes(position, rvec, focal_px, cx, cy)
    F = pos.shape[0]
    g, g_gn, s_img = np.full((F, 3), np.nan), np.full((F, 3), np.nan), np.full(F, np.inf)
    for s in range(0, F, CHUNK):
        e = min(F, s + CHUNK)
        n = e - s
        o = _chunk_obs(obs, s, e)
        C, f, cxs, cys = _chunk((pos, fpx, x0, y0), s, e)
        if rv is None:
            R = _attitudes(C, f, cxs, cys, o, distortion)
            P, RP = _chunk((paper["points"], paper["imu_rp"]), s, e)
            gp = _paper_batch(
                P, o.leds_m, o.mask, f, RP[:, 0], RP[:, 1], cxs, cys, distortion, variant=paper["variant"]
            )
            g[s:e] = np.asarray(gp)[:n]
        else:
            R = _rotations(_chunk([rv], s, e)[0])
        gj, gg, si = _pose_batch(Pose(R, C, f, cxs, cys, distortion), o)
        if rv is not None:
            g[s:e], g_gn[s:e] = np.asarray(gj)[:n], np.asarray(gg)[:n]
        s_img[s:e] = np.asarray(si)[:n]
    g[~finite] = np.nan
    g_gn[~finite] = np.nan
    s_img[~finite] = np.inf
    return {"g": g, "g_gauss_newton": g_gn, "s_image": s_img}

"""Fisher information and Cramer-Rao bounds: the one builder for every model in the package.

With Gaussian measurement noise and Gaussian priors folded into whitened residuals ``r(x)``
(:mod:`occjax.geometry.residual`), the Fisher information of parameters ``x`` is ``J^T J`` with
``J = d r / d x`` at the truth (:func:`information`); the Cramer-Rao bound is its (pseudo-)inverse
(:func:`crlb`), and the Laplace covariance of an estimate is the same inverse at the estimate
(:func:`inverse_information`). Parameters shared by many frames (a focal length, intrinsics) are
bounded by the Schur complement of the per-frame blocks (:func:`schur_complement`).

:func:`fisher_information` is the joint model's information at a true pose, physical parameters
``[delta (3) rad (left increment on R_cw), position (3) m, focal px, (cx, cy) px]``.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from occjax.geometry.camera import NoDistortion, pinhole, project_camera_points
from occjax.geometry.observations import make_observations
from occjax.geometry.residual import camera_points, residuals
from occjax.geometry.rotation import R_wc_to_attitude, so3_exp


def information(fn, x: Float[Array, " k"], *args) -> Float[Array, "k k"]:
    """``J^T J`` of the whitened residuals ``fn(x, *args)`` at ``x`` (forward-mode Jacobian)."""
    J = jax.jacfwd(fn)(x, *args)
    return J.T @ J


def inverse_information(J: Float[Array, "m k"], rcond: float = 1e-15) -> tuple[Float[Array, "k k"], Float[Array, ""]]:
    """``(J^T J)^-1`` of a whitened-residual Jacobian, and the condition number of the
    column-scaled information (scale-free: a parameter in mm or m gives the same number).

    Directions with eigenvalue below ``rcond`` x the largest get zero variance in the
    pseudo-inverse (compare ``cond`` with a limit to know that it happened)."""
    dsc = jnp.sqrt(jnp.clip(jnp.sum(J**2, 0), 1e-300))
    Jn = J / dsc
    ev, V = jnp.linalg.eigh(Jn.T @ Jn)
    cond = ev[-1] / jnp.maximum(ev[0], ev[-1] * 1e-300)
    inv_ev = jnp.where(ev > ev[-1] * rcond, 1.0 / jnp.where(ev > 0, ev, 1.0), 0.0)
    cov = (V * inv_ev) @ V.T / dsc[:, None] / dsc[None, :]
    return cov, cond


def crlb(fim):
    """Cramer-Rao bound (covariance lower bound) = FIM^-1 (pseudo-inverse if singular)."""
    return jnp.linalg.pinv(fim, hermitian=True, rtol=1e-15)


def schur_complement(U, W, V):
    """Information of shared parameters after eliminating per-frame ones.

    U (F, p, p) per-frame blocks, W (F, p, s) per-frame/shared cross terms, V (s, s) shared block:
    ``S = V - sum_i W_i^T U_i^+ W_i`` (pseudo-inverses of near-singular frame blocks)."""
    Uinv = jnp.linalg.pinv(U, hermitian=True)
    return V - jnp.einsum("fki,fkl,flj->ij", W, Uinv, W)


@functools.partial(jax.jit, static_argnames=("estimate_focal", "estimate_pp"))
def _fim(position_m, rvec, camera, obs, estimate_focal, estimate_pp):
    R = so3_exp(rvec)
    f0, cx0, cy0 = camera.intrinsics.fx, camera.intrinsics.cx, camera.intrinsics.cy

    def fn(x):
        Rx = so3_exp(x[:3]) @ R
        k = 6
        f = x[k] if estimate_focal else f0
        k += int(estimate_focal)
        cx, cy = (x[k], x[k + 1]) if estimate_pp else (cx0, cy0)
        cam = pinhole(f, cx, cy, distortion=camera.distortion)
        return residuals(Rx, x[3:6], cam, obs)

    x = (
        [jnp.zeros(3), position_m]
        + ([f0[None]] if estimate_focal else [])
        + ([jnp.stack([cx0, cy0])] if estimate_pp else [])
    )
    return information(fn, jnp.concatenate(x))


def fisher_information(
    position_m,
    rvec,
    focal_px,
    led_world,
    mask=None,
    *,
    cx=0.0,
    cy=0.0,
    distortion=None,
    pixel_sigma=1.0,
    imu_sigma=None,
    focal_prior_sigma=None,
    estimate_focal=True,
    estimate_pp=False,
):
    """Fisher information (k, k) at the true pose, physical parameters (see module doc). Jitted.

    position_m (3,), rvec (3,) world->camera, focal_px (), led_world (N, 3), mask (N,);
    pixel_sigma scalar, (N,), (N, 2) or a covariance (N, 2, 2); imu_sigma: gyroscope roll/pitch
    sigma (rad) or None; focal_prior_sigma (px) or None; distortion: the lens (known).
    """
    a = lambda x: jnp.asarray(x, jnp.float64)
    position_m, rvec, led_world = a(position_m), a(rvec), a(led_world)
    camera = pinhole(focal_px, cx, cy, distortion=NoDistortion() if distortion is None else distortion)
    R = so3_exp(rvec)
    roll, pitch, _ = R_wc_to_attitude(R.T)
    ps = a(pixel_sigma)
    noise = dict(cov_px=ps) if ps.ndim == 3 else dict(sigma_px=ps)
    obs0 = make_observations(jnp.zeros((led_world.shape[0], 2)), led_world, mask, **noise)
    uv = project_camera_points(camera_points(R, position_m, obs0), camera)  # noise-free: J does not depend on it
    obs = make_observations(
        uv,
        led_world,
        obs0.mask,
        **noise,
        imu_rp_rad=jnp.stack([roll, pitch]),
        imu_sigma_rad=imu_sigma,
        focal_prior=None if focal_prior_sigma is None else (focal_px, focal_prior_sigma),
    )
    return _fim(position_m, rvec, camera, obs, bool(estimate_focal), bool(estimate_pp))


def position_crlb_rmse(fim):
    """sqrt(trace of the position block of the CRLB) (m): the bound on 3D position RMSE."""
    c = crlb(fim)
    return jnp.sqrt(jnp.trace(c[3:6, 3:6]))


def correlation(cov, i, j):
    return cov[i, j] / jnp.sqrt(cov[i, i] * cov[j, j])


def tvec_jacobian(position_m, rvec):
    """d tvec / d [delta (3), position (3)] at the pose (3, 6); tvec = -exp(delta) R C."""
    R = so3_exp(jnp.asarray(rvec, jnp.float64))
    fn = lambda q: -(so3_exp(q[:3]) @ R) @ q[3:6]
    return jax.jacfwd(fn)(jnp.concatenate([jnp.zeros(3), jnp.asarray(position_m, jnp.float64)]))


def f_tz_correlation(cov, position_m, rvec):
    """Correlation between focal length (index 6) and tvec z (camera-frame depth of the origin)."""
    G = jnp.zeros((2, cov.shape[0]))
    G = G.at[0, :6].set(tvec_jacobian(position_m, rvec)[2])
    G = G.at[1, 6].set(1.0)
    c = G @ cov @ G.T
    return c[0, 1] / jnp.sqrt(c[0, 0] * c[1, 1])


def multi_frame_fim(fims, n_shared=1):
    """Assemble the information of several frames sharing the last ``n_shared`` parameters.

    fims: (F, k, k) per-frame information with parameters [pose (k - n_shared), shared]. Returns
    the ((k - n_shared) F + n_shared)^2 joint information (poses frame by frame, shared last).
    """
    fims = np.asarray(fims)
    F, k, _ = fims.shape
    p = k - n_shared
    out = np.zeros((p * F + n_shared, p * F + n_shared))
    for i in range(F):
        idx = np.r_[np.arange(p * i, p * (i + 1)), np.arange(p * F, p * F + n_shared)]
        out[np.ix_(idx, idx)] += fims[i]
    return out

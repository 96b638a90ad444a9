"""Fisher information and Cramer-Rao bounds of the joint model (:mod:`occjax.geometry.solve`), in JAX.

With Gaussian LED-centre noise (``pixel_sigma``) and Gaussian gyroscope / focal priors, the Fisher
information of the parameters is ``J^T J`` of the whitened residuals at the truth. Parameters
(physical units): ``[delta (3) rad (left increment on R_cw), position (3) m, focal px,
(cx, cy) px]``. Also: the multi-frame information with a shared focal length, and the f-depth
correlation.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from occjax.geometry import R_wc_to_attitude, project, so3_exp
from occjax.geometry.solve import FrameData, SolveConfig, physical, residuals, setup


@functools.partial(jax.jit, static_argnames=("estimate_focal", "estimate_pp"))
def _fim(position_m, rvec, focal_px, led_world, mask, cx, cy, pixel_sigma, imu_w, prior_w, estimate_focal, estimate_pp):
    R = so3_exp(rvec)
    roll, pitch, _ = R_wc_to_attitude(R.T)
    uv = project(led_world, rvec, -R @ position_m, focal_px, cx=cx, cy=cy)
    data = FrameData(
        jnp.where(mask[:, None], uv, 0.0),
        jnp.where(mask[:, None], led_world, 0.0),
        mask,
        focal_px,
        jnp.stack([focal_px, prior_w]),
        jnp.stack([roll, pitch]),
        imu_w,
        pixel_sigma,
        cx,
        cy,
        jnp.asarray(False),
    )
    config = SolveConfig(estimate_focal=estimate_focal, estimate_pp=estimate_pp)
    args, p = setup(data, config, R, position_m, focal_px)
    J = jax.jacfwd(lambda q: residuals(q, args, config))(p)
    G = jax.jacfwd(physical)(p, args, config)
    Jp = jnp.linalg.solve(G.T, J.T).T  # d r / d physical
    return Jp.T @ Jp


def fisher_information(
    position_m,
    rvec,
    focal_px,
    led_world,
    mask=None,
    *,
    cx=0.0,
    cy=0.0,
    pixel_sigma=1.0,
    imu_sigma=None,
    focal_prior_sigma=None,
    estimate_focal=True,
    estimate_pp=False,
):
    """Fisher information (k, k) at the true pose, physical parameters (see module doc). Jitted.

    position_m (3,), rvec (3,) world->camera, focal_px (), led_world (N, 3), mask (N,).
    imu_sigma: gyroscope roll/pitch sigma (rad) or None; focal_prior_sigma (px) or None.
    """
    a = lambda x: jnp.asarray(x, jnp.float64)
    led_world = a(led_world)
    mask = jnp.ones(led_world.shape[0], bool) if mask is None else jnp.asarray(mask, bool)
    imu_w = 0.0 if imu_sigma is None else 1.0 / imu_sigma
    prior_w = 0.0 if focal_prior_sigma is None else 1.0 / focal_prior_sigma
    return _fim(
        a(position_m),
        a(rvec),
        a(focal_px),
        led_world,
        mask,
        a(cx),
        a(cy),
        a(pixel_sigma),
        a(imu_w),
        a(prior_w),
        bool(estimate_focal),
        bool(estimate_pp),
    )


def crlb(fim):
    """Cramer-Rao bound (covariance lower bound) = FIM^-1 (pseudo-inverse if singular)."""
    return jnp.linalg.pinv(fim, hermitian=True, rtol=1e-15)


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

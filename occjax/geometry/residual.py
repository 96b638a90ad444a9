"""The one measurement model's residual function: LED reprojection, IMU roll/pitch, focal prior.

For a pose (``R_cw`` world->camera rotation, camera centre ``C``) and a camera (intrinsics +
distortion), the whitened residuals of a frame's :class:`~occjax.geometry.observations.Observations`
are

- per LED: ``L_i^-1 (project(P_i) - u_i)`` with ``cov_i = L_i L_i^T`` (0 where masked),
- IMU: ``wrap(roll - roll_imu) / sigma_imu`` and the same for pitch (0 without an IMU; yaw free;
  ``R_wc = Rz(yaw) Ry(pitch) Rx(roll)``),
- focal prior: ``(fx - mean) / sigma`` (0 without a prior),

so ``0.5 |r|^2`` is the negative log-likelihood (with the priors: posterior) up to a constant.
Every solver, the posterior and the Cramer-Rao bound use this function with their own
parametrisation of the pose; subsets of LEDs are ``obs.with_mask(...)``.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

from occjax.geometry.camera import Camera, project_camera_points
from occjax.geometry.observations import Observations
from occjax.geometry.rotation import R_wc_to_attitude


def wrap_angle(a):
    """Angle(s) wrapped to (-pi, pi]."""
    return jnp.arctan2(jnp.sin(a), jnp.cos(a))


def camera_points(R_cw: Float[Array, "3 3"], C: Float[Array, " 3"], obs: Observations) -> Float[Array, "n 3"]:
    """The frame's LEDs in the camera frame (m); masked slots get depth 1 (finite filler)."""
    Xc = (obs.leds_m - C) @ R_cw.T
    return Xc.at[:, 2].set(jnp.where(obs.mask, Xc[:, 2], 1.0))


def reprojection_residuals(
    R_cw: Float[Array, "3 3"], C: Float[Array, " 3"], camera: Camera, obs: Observations
) -> tuple[Float[Array, "n 2"], Float[Array, " n"]]:
    """Whitened reprojection residuals (N, 2) (0 where masked) and the LEDs' camera depths (N,) m."""
    Xc = camera_points(R_cw, C, obs)
    uv = project_camera_points(Xc, camera)
    return obs.whiten(uv - obs.uv_px), Xc[:, 2]


def prior_residuals(R_cw: Float[Array, "3 3"], camera: Camera, obs: Observations) -> Float[Array, " 3"]:
    """Whitened IMU roll, pitch and focal-prior residuals (3,) (0 for an absent prior)."""
    roll, pitch, _ = R_wc_to_attitude(R_cw.T)
    imu = obs.imu_weight * wrap_angle(jnp.stack([roll, pitch]) - obs.imu_rp_rad)
    fp = (camera.intrinsics.fx - obs.focal_prior_px) * obs.focal_weight
    return jnp.concatenate([imu, fp[None]])


def residuals(
    R_cw: Float[Array, "3 3"], C: Float[Array, " 3"], camera: Camera, obs: Observations
) -> Float[Array, " m"]:
    """All whitened residuals of one frame, (2N + 3,): reprojection (row-major), IMU, focal prior."""
    e, _ = reprojection_residuals(R_cw, C, camera, obs)
    return jnp.concatenate([e.ravel(), prior_residuals(R_cw, camera, obs)])

"""Rotations and attitude: the conventions every stage shares (OpenCV calib3d conventions).

- Camera frame: x right, y down, z forward (optical axis). Pixels: u right, v down, origin at the
  centre of the top-left pixel.
- World frame: z up; ceiling LEDs have z > camera z.
- ``rvec, tvec`` map world to camera, ``X_c = R(rvec) @ X_w + tvec``, as ``cv2.solvePnP`` returns.
  The camera centre is ``C = -R.T @ tvec``.
- Attitude (IMU convention of ``imu.csv``): the camera-to-world rotation is
  ``R_wc = Rz(yaw) @ Ry(pitch) @ Rx(roll)``. At roll = pitch = yaw = 0 the camera looks straight up
  (optical axis = world +z) with camera x = world x and camera y = world y. Roll turns about the
  camera x axis, pitch about the camera y axis (the paper's beta and alpha); gravity fixes roll and
  pitch, not yaw.

All functions are JAX, batch-first, differentiable and NaN-safe at zero rotation.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)


def skew(w, xp=jnp):
    """Cross-product matrix [w]x of (..., 3) vectors -> (..., 3, 3); ``xp``: jax.numpy or numpy."""
    z = xp.zeros_like(w[..., 0])
    return xp.stack(
        [
            xp.stack([z, -w[..., 2], w[..., 1]], -1),
            xp.stack([w[..., 2], z, -w[..., 0]], -1),
            xp.stack([-w[..., 1], w[..., 0], z], -1),
        ],
        -2,
    )


def so3_exp(rvec, xp=jnp):
    """Rotation matrix of an axis-angle vector (Rodrigues). rvec: (..., 3) rad -> (..., 3, 3).

    Uses a Taylor series below 1e-4 rad (squared-norm guarded), so value and gradient are exact
    and finite at zero rotation. ``xp``: jax.numpy (differentiable) or numpy (host side).
    """
    rvec = xp.asarray(rvec, dtype=xp.float64)
    theta2 = xp.sum(rvec * rvec, -1)
    small = theta2 < 1e-8
    safe2 = xp.where(small, 1.0, theta2)
    theta = xp.sqrt(safe2)
    a = xp.where(small, 1.0 - theta2 / 6.0 + theta2**2 / 120.0, xp.sin(theta) / theta)
    b = xp.where(small, 0.5 - theta2 / 24.0 + theta2**2 / 720.0, (1.0 - xp.cos(theta)) / safe2)
    K = skew(rvec, xp)
    return xp.eye(3, dtype=rvec.dtype) + a[..., None, None] * K + b[..., None, None] * (K @ K)


def so3_log(R, xp=jnp):
    """Axis-angle vector of a rotation matrix. R: (..., 3, 3) -> (..., 3); valid for angles < pi - 1e-6."""
    R = xp.asarray(R, dtype=xp.float64)
    tr = R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2]
    cos = xp.clip((tr - 1.0) / 2.0, -1.0, 1.0)
    w = xp.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    small = cos > 1.0 - 1e-10
    theta = xp.arccos(xp.where(small, 0.0, cos))
    sin = xp.sin(theta)
    factor = xp.where(small, 0.5 + (1.0 - cos) / 12.0, theta / (2.0 * xp.where(small, 1.0, sin)))
    return factor[..., None] * w


def rot_x(a):
    c, s, o, z = jnp.cos(a), jnp.sin(a), jnp.ones_like(a), jnp.zeros_like(a)
    return jnp.stack([jnp.stack([o, z, z], -1), jnp.stack([z, c, -s], -1), jnp.stack([z, s, c], -1)], -2)


def rot_y(a):
    c, s, o, z = jnp.cos(a), jnp.sin(a), jnp.ones_like(a), jnp.zeros_like(a)
    return jnp.stack([jnp.stack([c, z, s], -1), jnp.stack([z, o, z], -1), jnp.stack([-s, z, c], -1)], -2)


def rot_z(a):
    c, s, o, z = jnp.cos(a), jnp.sin(a), jnp.ones_like(a), jnp.zeros_like(a)
    return jnp.stack([jnp.stack([c, -s, z], -1), jnp.stack([s, c, z], -1), jnp.stack([z, z, o], -1)], -2)


def attitude_to_R_wc(roll, pitch, yaw=0.0):
    """Camera-to-world rotation from IMU roll, pitch, yaw (rad): Rz(yaw) Ry(pitch) Rx(roll)."""
    roll, pitch, yaw = jnp.broadcast_arrays(*(jnp.asarray(v, dtype=jnp.float64) for v in (roll, pitch, yaw)))
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


def R_wc_to_attitude(R_wc, xp=jnp):
    """Inverse of :func:`attitude_to_R_wc`: (..., 3, 3) -> roll, pitch, yaw (rad), |pitch| < pi/2."""
    pitch = xp.arcsin(xp.clip(-R_wc[..., 2, 0], -1.0, 1.0))
    roll = xp.arctan2(R_wc[..., 2, 1], R_wc[..., 2, 2])
    yaw = xp.arctan2(R_wc[..., 1, 0], R_wc[..., 0, 0])
    return roll, pitch, yaw


def pose_from_attitude(position_m, roll, pitch, yaw=0.0):
    """OpenCV (rvec, tvec) of a camera at world ``position_m`` (3,) with the given attitude."""
    R_wc = attitude_to_R_wc(roll, pitch, yaw)
    R_cw = jnp.swapaxes(R_wc, -1, -2)
    tvec = -(R_cw @ jnp.asarray(position_m, dtype=jnp.float64)[..., None])[..., 0]
    return so3_log(R_cw), tvec


def camera_center(rvec, tvec):
    """World position of the camera centre, C = -R^T t. (..., 3), (..., 3) -> (..., 3) m."""
    R = so3_exp(rvec)
    return -(jnp.swapaxes(R, -1, -2) @ jnp.asarray(tvec)[..., None])[..., 0]


# ---------------------------------------------------------------- NumPy twins (host-side bookkeeping)
# The same formulas in NumPy, for concrete arrays outside jit: each eager ``jax.numpy`` call
# dispatches (and in a new process compiles) a small program, ~20 ms for one so3_exp of a frame.


def skew_np(w):
    """NumPy :func:`skew`: (..., 3) -> (..., 3, 3)."""
    return skew(np.asarray(w, dtype=np.float64), np)


def so3_exp_np(rvec):
    """NumPy :func:`so3_exp` (same series below 1e-4 rad): (..., 3) rad -> (..., 3, 3)."""
    return so3_exp(rvec, np)


def so3_log_np(R):
    """NumPy :func:`so3_log`: (..., 3, 3) -> (..., 3)."""
    return so3_log(R, np)


def R_wc_to_attitude_np(R_wc):
    """NumPy :func:`R_wc_to_attitude`: (..., 3, 3) -> roll, pitch, yaw (rad)."""
    return R_wc_to_attitude(np.asarray(R_wc, dtype=np.float64), np)

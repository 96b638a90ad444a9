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


def skew(w):
    """Cross-product matrix [w]x of (..., 3) vectors -> (..., 3, 3)."""
    z = jnp.zeros_like(w[..., 0])
    return jnp.stack(
        [
            jnp.stack([z, -w[..., 2], w[..., 1]], -1),
            jnp.stack([w[..., 2], z, -w[..., 0]], -1),
            jnp.stack([-w[..., 1], w[..., 0], z], -1),
        ],
        -2,
    )


def so3_exp(rvec):
    """Rotation matrix of an axis-angle vector (Rodrigues). rvec: (..., 3) rad -> (..., 3, 3).

    Uses a Taylor series below 1e-4 rad (squared-norm guarded), so value and gradient are exact
    and finite at zero rotation.
    """
    rvec = jnp.asarray(rvec)
    theta2 = jnp.sum(rvec * rvec, -1)
    small = theta2 < 1e-8
    safe2 = jnp.where(small, 1.0, theta2)
    theta = jnp.sqrt(safe2)
    a = jnp.where(small, 1.0 - theta2 / 6.0 + theta2**2 / 120.0, jnp.sin(theta) / theta)
    b = jnp.where(small, 0.5 - theta2 / 24.0 + theta2**2 / 720.0, (1.0 - jnp.cos(theta)) / safe2)
    K = skew(rvec)
    eye = jnp.broadcast_to(jnp.eye(3, dtype=rvec.dtype), K.shape)
    return eye + a[..., None, None] * K + b[..., None, None] * (K @ K)


def so3_log(R):
    """Axis-angle vector of a rotation matrix. R: (..., 3, 3) -> (..., 3); valid for angles < pi - 1e-6."""
    R = jnp.asarray(R)
    tr = R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2]
    cos = jnp.clip((tr - 1.0) / 2.0, -1.0, 1.0)
    w = jnp.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    small = cos > 1.0 - 1e-10
    theta = jnp.arccos(jnp.where(small, 0.0, cos))
    sin = jnp.sin(theta)
    factor = jnp.where(small, 0.5 + (1.0 - cos) / 12.0, theta / (2.0 * jnp.where(small, 1.0, sin)))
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


def R_wc_to_attitude(R_wc):
    """Inverse of :func:`attitude_to_R_wc`: (..., 3, 3) -> roll, pitch, yaw (rad), |pitch| < pi/2."""
    pitch = jnp.arcsin(jnp.clip(-R_wc[..., 2, 0], -1.0, 1.0))
    roll = jnp.arctan2(R_wc[..., 2, 1], R_wc[..., 2, 2])
    yaw = jnp.arctan2(R_wc[..., 1, 0], R_wc[..., 0, 0])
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
    w = np.asarray(w, dtype=np.float64)
    K = np.zeros(w.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2] = -w[..., 2], w[..., 1]
    K[..., 1, 0], K[..., 1, 2] = w[..., 2], -w[..., 0]
    K[..., 2, 0], K[..., 2, 1] = -w[..., 1], w[..., 0]
    return K


def so3_exp_np(rvec):
    """NumPy :func:`so3_exp` (same series below 1e-4 rad): (..., 3) rad -> (..., 3, 3)."""
    rvec = np.asarray(rvec, dtype=np.float64)
    theta2 = np.sum(rvec * rvec, -1)
    small = theta2 < 1e-8
    safe2 = np.where(small, 1.0, theta2)
    theta = np.sqrt(safe2)
    a = np.where(small, 1.0 - theta2 / 6.0 + theta2**2 / 120.0, np.sin(theta) / theta)
    b = np.where(small, 0.5 - theta2 / 24.0 + theta2**2 / 720.0, (1.0 - np.cos(theta)) / safe2)
    K = skew_np(rvec)
    return np.eye(3) + a[..., None, None] * K + b[..., None, None] * (K @ K)


def so3_log_np(R):
    """NumPy :func:`so3_log`: (..., 3, 3) -> (..., 3)."""
    R = np.asarray(R, dtype=np.float64)
    tr = R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2]
    cos = np.clip((tr - 1.0) / 2.0, -1.0, 1.0)
    w = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    small = cos > 1.0 - 1e-10
    theta = np.arccos(np.where(small, 0.0, cos))
    sin = np.sin(theta)
    factor = np.where(small, 0.5 + (1.0 - cos) / 12.0, theta / (2.0 * np.where(small, 1.0, sin)))
    return factor[..., None] * w


def R_wc_to_attitude_np(R_wc):
    """NumPy :func:`R_wc_to_attitude`: (..., 3, 3) -> roll, pitch, yaw (rad)."""
    R_wc = np.asarray(R_wc, dtype=np.float64)
    pitch = np.arcsin(np.clip(-R_wc[..., 2, 0], -1.0, 1.0))
    roll = np.arctan2(R_wc[..., 2, 1], R_wc[..., 2, 2])
    yaw = np.arctan2(R_wc[..., 1, 0], R_wc[..., 0, 0])
    return roll, pitch, yaw

"""The rotation functions: the NumPy twins against the JAX originals, and both against OpenCV and scipy."""

import numpy as np
import pytest

from occjax.geometry import rotation as rot


@pytest.fixture(scope="module")
def rvecs():
    rng = np.random.default_rng(3)
    big = rng.normal(size=(40, 3)) * rng.uniform(0.0, 3.0, size=(40, 1))
    tiny = rng.normal(size=(10, 3)) * 1e-6  # the Taylor branch (|rvec| < 1e-4)
    return np.concatenate([big, tiny, np.zeros((1, 3))])


def test_so3_exp_np_matches_jax(rvecs):
    R = rot.so3_exp_np(rvecs)
    np.testing.assert_allclose(R, np.asarray(rot.so3_exp(rvecs)), atol=1e-14)
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-13)
    assert rot.so3_exp_np(rvecs[0]).shape == (3, 3)


def test_so3_log_np_matches_jax(rvecs):
    R = rot.so3_exp_np(rvecs)
    w = rot.so3_log_np(R)
    np.testing.assert_allclose(w, np.asarray(rot.so3_log(R)), atol=1e-12)
    small = np.linalg.norm(rvecs, axis=1) < np.pi - 1e-3
    np.testing.assert_allclose(w[small], rvecs[small], atol=1e-9)  # inverse of exp below pi


def test_attitude_np_matches_jax(rvecs):
    R_wc = np.swapaxes(rot.so3_exp_np(rvecs), 1, 2)
    for a, b in zip(rot.R_wc_to_attitude_np(R_wc), rot.R_wc_to_attitude(R_wc), strict=True):
        np.testing.assert_allclose(a, np.asarray(b), atol=1e-14)
    roll, pitch, yaw = 0.1, -0.2, 2.5  # closed form: the attitude of attitude_to_R_wc
    got = rot.R_wc_to_attitude_np(np.asarray(rot.attitude_to_R_wc(roll, pitch, yaw)))
    np.testing.assert_allclose(got, (roll, pitch, yaw), atol=1e-14)


@pytest.mark.parametrize("xp", ["jax", "numpy"])
def test_rotations_match_opencv_and_scipy(rvecs, xp):
    """Both array modules against independent implementations: cv2.Rodrigues (exp and log) and
    scipy's intrinsic Z-Y-X Euler angles (the IMU convention Rz(yaw) Ry(pitch) Rx(roll))."""
    import cv2
    import jax.numpy as jnp
    from scipy.spatial.transform import Rotation

    mod = jnp if xp == "jax" else np
    n = np.linalg.norm(rvecs, axis=1)
    keep = (n > 1e-4) & (n < np.pi - 1e-3)  # so3_log is defined below pi; OpenCV rounds tiny angles to 0
    R = np.asarray(rot.so3_exp(rvecs, mod))
    R_cv = np.stack([cv2.Rodrigues(r)[0] for r in rvecs])
    np.testing.assert_allclose(R, R_cv, atol=1e-12)
    w = np.asarray(rot.so3_log(R_cv[keep], mod))
    w_cv = np.stack([cv2.Rodrigues(m)[0][:, 0] for m in R_cv[keep]])
    np.testing.assert_allclose(w, w_cv, atol=1e-9)
    tiny = n < 1e-4  # there the closed form: log(exp(w)) = w
    np.testing.assert_allclose(np.asarray(rot.so3_log(R_cv[tiny], mod)), rvecs[tiny], atol=1e-15)
    roll, pitch, yaw = (np.asarray(a) for a in rot.R_wc_to_attitude(mod.asarray(R_cv), mod))
    yaw_s, pitch_s, roll_s = Rotation.from_matrix(R_cv).as_euler("ZYX").T
    np.testing.assert_allclose(np.stack([roll, pitch, yaw]), np.stack([roll_s, pitch_s, yaw_s]), atol=1e-9)

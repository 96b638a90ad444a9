"""The NumPy twins of the rotation functions (host-side bookkeeping) against the JAX originals."""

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

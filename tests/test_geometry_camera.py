"""Camera conventions against OpenCV and closed forms."""

import cv2
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from occjax import geometry as C


@pytest.mark.parametrize("seed", range(5))
def test_so3_exp_matches_cv2_rodrigues(seed):
    r = np.random.default_rng(seed).normal(size=3)
    r *= (0.1 if seed == 0 else 0.5 + 2.5 * seed / 5) / np.linalg.norm(r)
    R_cv, _ = cv2.Rodrigues(r)
    np.testing.assert_allclose(C.so3_exp(jnp.asarray(r)), R_cv, atol=1e-12)
    np.testing.assert_allclose(C.so3_log(C.so3_exp(jnp.asarray(r))), r, atol=1e-9)


def test_so3_nan_safe_at_zero():
    f = lambda w: jnp.sum(C.so3_exp(w) @ jnp.array([1.0, 2.0, 3.0]))
    g = jax.grad(f)(jnp.zeros(3))
    assert np.all(np.isfinite(g))
    # d/dw (R v) at 0 = -[v]x ... summed over rows: gradient = cross(v, 1) ordering check vs finite diff
    eps = 1e-6
    fd = np.array([(f(jnp.eye(3)[k] * eps) - f(-jnp.eye(3)[k] * eps)) / (2 * eps) for k in range(3)])
    np.testing.assert_allclose(g, fd, atol=1e-6)
    assert np.all(np.isfinite(C.so3_log(jnp.eye(3))))
    assert np.all(np.isfinite(jax.jacfwd(C.so3_log)(jnp.eye(3))))


def test_project_matches_cv2_projectpoints():
    rng = np.random.default_rng(3)
    pts = rng.uniform([-1, -1, 2], [1, 1, 3], size=(10, 3))
    rvec, tvec = rng.normal(size=3) * 0.2, rng.normal(size=3) * 0.1
    K = np.array([[650.0, 0, 300.0], [0, 640.0, 410.0], [0, 0, 1]])
    dist = np.array([-0.1, 0.02, 0, 0])
    ref, _ = cv2.projectPoints(pts, rvec, tvec, K, dist)
    ours = C.project(pts, rvec, tvec, 650.0, 640.0, 300.0, 410.0, k1=-0.1, k2=0.02)
    np.testing.assert_allclose(ours, ref[:, 0], atol=1e-9)


def test_attitude_convention():
    # level camera looks up: a point straight above projects to the principal point
    rvec, tvec = C.pose_from_attitude(jnp.array([1.0, 2.0, 0.0]), 0.0, 0.0, 0.0)
    uv = C.project(jnp.array([[1.0, 2.0, 3.0], [1.5, 2.0, 3.0]]), rvec, tvec, 600.0, cx=400.0, cy=300.0)
    np.testing.assert_allclose(uv[0], [400.0, 300.0], atol=1e-9)
    assert uv[1, 0] > 400.0  # world +x is image right
    np.testing.assert_allclose(C.camera_center(rvec, tvec), [1.0, 2.0, 0.0], atol=1e-12)
    # roll, pitch, yaw round trip; gravity in the camera frame does not depend on yaw
    R = C.attitude_to_R_wc(0.1, -0.2, 0.7)
    np.testing.assert_allclose(jnp.stack(C.R_wc_to_attitude(R)), [0.1, -0.2, 0.7], atol=1e-12)
    g1 = C.attitude_to_R_wc(0.1, -0.2, 0.0).T @ jnp.array([0, 0, -1.0])
    np.testing.assert_allclose(R.T @ jnp.array([0, 0, -1.0]), g1, atol=1e-12)
    # positive roll (about camera x) tilts the optical axis towards world -y
    axis = C.attitude_to_R_wc(0.2, 0.0) @ jnp.array([0, 0, 1.0])
    assert axis[1] < 0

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
    ours = C.project(
        pts, rvec, tvec, C.pinhole(650.0, 300.0, 410.0, fy=640.0, distortion=C.RadialTangential(-0.1, 0.02))
    )
    np.testing.assert_allclose(ours, ref[:, 0], atol=1e-9)


def test_attitude_convention():
    # level camera looks up: a point straight above projects to the principal point
    rvec, tvec = C.pose_from_attitude(jnp.array([1.0, 2.0, 0.0]), 0.0, 0.0, 0.0)
    uv = C.project(jnp.array([[1.0, 2.0, 3.0], [1.5, 2.0, 3.0]]), rvec, tvec, C.pinhole(600.0, 400.0, 300.0))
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


# ---------------------------------------------------------------- camera model (intrinsics, distortion)

LENSES = [  # OpenCV distCoeffs (k1, k2, p1, p2, k3): none, phone-like barrel, tangential, pincushion + k3
    (0.0, 0.0, 0.0, 0.0, 0.0),
    (-0.1, 0.0, 0.0, 0.0, 0.0),
    (-0.12, 0.03, 1e-3, -8e-4, 0.0),
    (0.08, -0.02, -5e-4, 1e-3, 0.01),
]


def _camera(dist):
    return C.pinhole(3000.0, 2015.5, 1511.5, fy=3010.0, distortion=C.distortion_from_coefficients(dist))


def _points(seed, n=40):
    """World points that fill a 4032 x 3024 phone frame out to its corners (f 3000 px)."""
    rng = np.random.default_rng(seed)
    xn = rng.uniform([-0.67, -0.5], [0.67, 0.5], (n, 2))
    z = rng.uniform(1.5, 4.0, n)
    return np.c_[xn * z[:, None], z], rng.normal(size=3) * 0.05, rng.normal(size=3) * 0.02


@pytest.mark.parametrize("dist", LENSES)
def test_project_rad_tan_matches_cv2(dist):
    cam = _camera(dist)
    pts, rv, tv = _points(1)
    ref, _ = cv2.projectPoints(pts, rv, tv, np.asarray(cam.intrinsics.K), np.asarray(dist))
    np.testing.assert_allclose(C.project(pts, rv, tv, cam), ref[:, 0], atol=1e-8)
    assert float(
        jnp.max(
            jnp.abs(C.project(pts, rv, tv, cam) - C.project(pts, rv, tv, C.pinhole(3000.0, 2015.5, 1511.5, fy=3010.0)))
        )
    ) >= (0.0 if not any(dist) else 50.0)  # the phone-like lenses move the corners by tens of pixels


def _cv2_undistort(uv, K, d, P):
    """cv2.undistortPoints run to convergence (OpenCV 4: undistortPointsIter; 5: a criteria argument)."""
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-15)
    if hasattr(cv2, "undistortPointsIter"):
        return cv2.undistortPointsIter(uv[:, None], K, d, None, P, crit)[:, 0]
    return cv2.undistortPoints(uv[:, None], K, d, None, None, P, crit)[:, 0]


@pytest.mark.parametrize("dist", LENSES)
def test_undistort_matches_cv2(dist):
    cam = _camera(dist)
    pts, rv, tv = _points(2)
    uv = np.asarray(C.project(pts, rv, tv, cam))
    K, d = np.asarray(cam.intrinsics.K), np.asarray(dist)
    ref = _cv2_undistort(uv, K, d, K)
    ours = np.asarray(C.undistort(uv, cam))
    np.testing.assert_allclose(ours, ref, atol=1e-6)
    # the exact inverse of project: pinhole pixels of the same points
    pin = np.asarray(C.project(pts, rv, tv, C.pinhole(3000.0, 2015.5, 1511.5, fy=3010.0)))
    np.testing.assert_allclose(ours, pin, atol=1e-8)
    np.testing.assert_allclose(C.normalised_rays(uv, cam), _cv2_undistort(uv, K, d, None), atol=1e-9)


def test_undistort_agrees_with_cv2_default_where_it_converges():
    """cv2.undistortPoints runs 5 fixed-point steps: equal to ours on a mild lens."""
    cam = _camera((-0.02, 0.0, 0.0, 0.0, 0.0))
    uv = np.asarray(C.project(*_points(3), cam))
    K = np.asarray(cam.intrinsics.K)
    ref = cv2.undistortPoints(uv[:, None], K, np.array([-0.02, 0.0, 0.0, 0.0]), P=K)[:, 0]
    np.testing.assert_allclose(C.undistort(uv, cam), ref, atol=1e-3)


def test_undistort_jit_and_differentiable():
    """jit-able; d undistort / d k1 equals the implicit-function derivative -(dD/dx)^-1 dD/dk1."""
    uv = jnp.array([[3800.0, 2900.0], [100.0, 80.0], [2015.5, 1511.5]])

    def und(k1):
        return C.undistort(uv, C.pinhole(3000.0, 2015.5, 1511.5, distortion=C.RadialTangential(k1, 0.01)))

    g = jax.jit(jax.jacfwd(und))(-0.1)
    eps = 1e-6
    fd = (und(-0.1 + eps) - und(-0.1 - eps)) / (2 * eps)
    np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-6)
    assert np.all(np.abs(g[:2]) > 10.0) and np.allclose(g[2], 0.0)  # the principal point does not move


def test_intrinsics_skew_and_round_trip():
    it = C.Intrinsics(600.0, 610.0, 400.0, 300.0, skew=2.5)
    xd = jnp.array([[0.1, -0.2], [0.3, 0.05]])
    uv = it.to_pixels(xd)
    np.testing.assert_allclose(uv, (np.asarray(it.K) @ np.c_[xd, np.ones(2)].T).T[:, :2], atol=1e-12)
    np.testing.assert_allclose(it.to_normalised(uv), xd, atol=1e-15)


def test_camera_batches_under_vmap():
    cams = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *[_camera(d) for d in LENSES[1:]])
    pts, rv, tv = _points(4, n=5)
    out = jax.vmap(lambda c: C.project(pts, rv, tv, c))(cams)
    for k, d in enumerate(LENSES[1:]):
        np.testing.assert_allclose(out[k], C.project(pts, rv, tv, _camera(d)), atol=1e-9)


# ---------------------------------------------------------------- observations and the residual function


def test_observations_whiten_is_cholesky():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(5, 2, 2))
    cov = A @ np.swapaxes(A, 1, 2) + 0.1 * np.eye(2)
    e = rng.normal(size=(5, 2))
    mask = np.array([True, True, False, True, True])
    obs = C.make_observations(np.zeros((5, 2)), np.ones((5, 3)), mask, cov_px=cov)
    w = np.asarray(obs.whiten(jnp.asarray(e)))
    for i in range(5):
        ref = np.linalg.solve(np.linalg.cholesky(cov[i]), e[i]) if mask[i] else np.zeros(2)
        np.testing.assert_allclose(w[i], ref, atol=1e-12)
    # isotropic sigma: exactly e / sigma
    obs = C.make_observations(np.zeros((5, 2)), np.ones((5, 3)), sigma_px=0.3)
    np.testing.assert_array_equal(np.asarray(obs.whiten(jnp.asarray(e))), e / 0.3)


def test_make_observations_conventions():
    uv = np.array([[1.0, 2.0], [np.nan, 3.0], [4.0, 5.0]])
    obs = C.make_observations(uv, np.ones((3, 3)), sigma_px=[0.5, 1.0, 2.0])
    assert obs.mask.tolist() == [True, False, True]  # a non-finite centre is no measurement
    assert np.all(np.isfinite(obs.uv_px)) and float(obs.cov_px[2, 1, 1]) == 4.0
    assert not np.isfinite(obs.imu_sigma_rad) and float(obs.imu_weight) == 0.0  # no IMU = sigma inf
    assert float(obs.focal_weight) == 0.0
    sub = obs.with_mask([True, True, False])
    assert sub.mask.tolist() == [True, False, False]
    with pytest.raises(ValueError, match="leds_m"):
        C.make_observations(np.zeros((3, 2)), np.zeros((4, 3)))


def test_residuals_match_a_direct_computation():
    rng = np.random.default_rng(7)
    leds = np.c_[rng.uniform(-1, 1, (4, 2)), np.full(4, 3.0)]
    Cw = np.array([0.1, 0.2, 1.0])
    R_cw = np.asarray(C.attitude_to_R_wc(0.1, -0.05, 0.3)).T
    cam = C.pinhole(600.0, 400.0, 300.0, distortion=C.RadialTangential(-0.1, 0.02, 1e-3, 0.0, 0.0))
    uv = rng.uniform(100, 700, (4, 2))
    obs = C.make_observations(
        uv,
        leds,
        [True, True, True, False],
        sigma_px=0.5,
        imu_rp_rad=(0.12, -0.04),
        imu_sigma_rad=0.01,
        focal_prior=(610.0, 5.0),
    )
    r = np.asarray(C.residuals(jnp.asarray(R_cw), jnp.asarray(Cw), cam, obs))
    rv, tv = cv2.Rodrigues(R_cw)[0], -R_cw @ Cw
    ref = cv2.projectPoints(leds, rv, tv, np.asarray(cam.intrinsics.K), np.array([-0.1, 0.02, 1e-3, 0.0, 0.0]))[0][:, 0]
    e = (ref - uv) / 0.5
    e[3] = 0.0
    np.testing.assert_allclose(r[:8], e.ravel(), atol=1e-8)
    np.testing.assert_allclose(r[8:], [(0.1 - 0.12) / 0.01, (-0.05 + 0.04) / 0.01, (600 - 610) / 5.0], atol=1e-9)

"""Paper ranging formulas (eq. 2-15, 22-25) against independent geometric constructions.

Truth: LEDs on a ceiling, image points from cv2.projectPoints, true distances from 3D geometry.
"""

import cv2
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from occjax import geometry as cam
from occjax.geometry import ranging as rg

F, CX, CY = 600.0, 400.0, 300.0
K = np.array([[F, 0, CX], [0, F, CY], [0, 0, 1.0]])
pair_j = jax.jit(rg.pair_ranging, static_argnames=("variant",))


def scene(seed, roll=0.0, pitch=0.0):
    rng = np.random.default_rng(seed)
    zc = 2.8
    C = np.array([*rng.uniform(-0.5, 0.5, 2), rng.uniform(0.8, 1.5)])
    A = np.array([*rng.uniform(-0.6, 0.6, 2), zc])
    B = A + np.array([*rng.normal(size=2), 0.0]) * 0.3
    yaw = rng.uniform(-np.pi, np.pi)
    R_wc = np.asarray(cam.attitude_to_R_wc(roll, pitch, yaw))
    R_cw = R_wc.T
    rvec = cv2.Rodrigues(R_cw)[0].ravel()
    tvec = -R_cw @ C
    uv = cv2.projectPoints(np.stack([A, B]), rvec, tvec, K, None)[0].reshape(2, 2)
    return A, B, C, uv, R_cw, yaw


def closest_on_line(A, B, P):
    d = (B - A) / np.linalg.norm(B - A)
    return A + np.dot(P - A, d) * d


@pytest.mark.parametrize("seed", range(4))
def test_eq4_parallel_distance_is_height(seed):
    A, B, C, uv, _, _ = scene(seed)
    d = rg.distance_parallel(rg.world_distance(A, B), rg.pixel_distance(uv[0], uv[1]), F)
    np.testing.assert_allclose(d, A[2] - C[2], rtol=1e-12)


@pytest.mark.parametrize("roll,pitch", [(0.0, 0.2), (0.3, 0.0), (0.2, -0.25), (-0.1, 0.4)])
def test_sensor_normal_is_optical_axis(roll, pitch):
    R_cw = cv2.Rodrigues(np.asarray(cam.pose_from_attitude(np.zeros(3), roll, pitch, 0.0)[0]))[0]
    axis = R_cw.T @ np.array([0, 0, 1.0])  # optical axis in world
    np.testing.assert_allclose(rg.sensor_normal(roll, pitch), axis, atol=1e-12)
    n_paper = np.asarray(rg.sensor_normal(roll, pitch, exact=False))
    cosang = n_paper @ axis / np.linalg.norm(n_paper)
    if roll == 0.0 or pitch == 0.0:  # paper's u x v is exact for a single-axis tilt
        np.testing.assert_allclose(cosang, 1.0, atol=1e-12)
    else:  # second order in the angles
        assert 1 - cosang < (roll * pitch) ** 2 and 1 - cosang > 0


@pytest.mark.parametrize("seed", range(3))
def test_eq9_11_angle_from_camera_frame(seed):
    rng = np.random.default_rng(seed)
    roll, pitch = rng.uniform(-0.4, 0.4, 2)
    A, B, C, uv, R_cw, yaw = scene(seed, roll, pitch)
    B = B + np.array([0, 0, 0.2])  # LED line not horizontal
    ab_c = R_cw @ (B - A)
    mu_true = np.arcsin(abs(ab_c[2]) / np.linalg.norm(ab_c))
    mu = rg.led_line_angle(A, B, rg.sensor_normal(roll, pitch, yaw=yaw))
    np.testing.assert_allclose(mu, mu_true, atol=1e-12)


def test_foot_point_perpendicular_and_vertical_line():
    pA, pB, c = np.array([10.0, 5.0]), np.array([10.0, 90.0]), np.array([40.0, 30.0])
    IE, t = rg.foot_point(pA, pB, c)
    np.testing.assert_allclose(IE, [10.0, 30.0])
    rng = np.random.default_rng(0)
    pA, pB, c = rng.normal(size=(3, 2)) * 100
    IE, t = rg.foot_point(pA, pB, c)
    assert abs(np.dot(np.asarray(IE) - c, pB - pA)) < 1e-9
    np.testing.assert_allclose(IE, pA + float(t) * (pB - pA))


@pytest.mark.parametrize("variant", rg.VARIANTS)
@pytest.mark.parametrize("seed", range(3))
def test_level_camera_chain_exact(variant, seed):
    """Sensor parallel to the ceiling: h, AF, E, EF equal the 3D construction for every variant."""
    A, B, C, uv, _, _ = scene(seed)
    r = pair_j(A, B, uv[0], uv[1], F, CX, CY, 0.0, 0.0, variant=variant)
    foot = np.array([C[0], C[1], A[2]])  # camera's vertical projection on the ceiling
    E_true = closest_on_line(A, B, foot)
    np.testing.assert_allclose(r.mu, 0.0, atol=1e-12)
    np.testing.assert_allclose(r.h, A[2] - C[2], rtol=1e-10)
    np.testing.assert_allclose(r.AF, np.linalg.norm(A - C), rtol=1e-10)
    np.testing.assert_allclose(r.E, E_true, atol=1e-10)
    np.testing.assert_allclose(r.EF, np.linalg.norm(E_true - C), rtol=1e-10)


@pytest.mark.parametrize("seed", range(4))
def test_rectified_chain_exact_under_tilt(seed):
    rng = np.random.default_rng(10 + seed)
    roll, pitch = rng.uniform(-0.35, 0.35, 2)
    A, B, C, uv, _, _ = scene(seed, roll, pitch)
    r = pair_j(A, B, uv[0], uv[1], F, CX, CY, roll, pitch, variant="rectified")
    E_true = closest_on_line(A, B, np.array([C[0], C[1], A[2]]))
    np.testing.assert_allclose(r.h, A[2] - C[2], rtol=1e-9)
    np.testing.assert_allclose(r.E, E_true, atol=1e-9)
    np.testing.assert_allclose(r.EF, np.linalg.norm(E_true - C), rtol=1e-9)


@pytest.mark.parametrize("tilt", [0.02, 0.05, 0.1])
def test_paper_chain_error_first_order_in_tilt(tilt):
    """As printed, eq. (6) is exact only for a level sensor; its height error grows ~ linearly."""
    errs = []
    for t in (tilt, tilt / 2):
        A, B, C, uv, _, yaw = scene(3, 0.0, t)
        r = pair_j(A, B, uv[0], uv[1], F, CX, CY, 0.0, t, variant="paper", yaw=yaw)
        errs.append(abs(float(r.h) - (A[2] - C[2])))
    assert errs[0] > 0 and 1.3 < errs[0] / errs[1] < 3.0


def test_sensitivity_eq25_against_projection():
    """1 px on the image length of a 17 cm pair at f = 600 px: the paper's ~3 cm near 1.75 m."""
    ab, f = 0.17, 600.0
    for dist in (1.0, 1.75, 2.5):
        A, B = np.array([-ab / 2, 0, dist]), np.array([ab / 2, 0, dist])
        uv = cv2.projectPoints(np.stack([A, B]), np.zeros(3), np.zeros(3), K, None)[0].reshape(2, 2)
        a = np.linalg.norm(uv[1] - uv[0])
        d_shift = ab * f / (a - 1.0)  # eq. 4 with the image length one pixel shorter
        np.testing.assert_allclose(rg.sensitivity_parallel(ab, dist, f), d_shift - dist, rtol=1e-10)
    assert 0.025 < float(rg.sensitivity_parallel(ab, 1.75, f)) < 0.035


def test_rectify_points_matches_level_projection():
    rng = np.random.default_rng(5)
    roll, pitch, yaw = 0.2, -0.15, 0.4
    C = np.array([0.1, 0.2, 1.0])
    P = np.c_[rng.uniform(-1, 1, (5, 2)), np.full(5, 3.0)]
    rv, tv = cam.pose_from_attitude(C, roll, pitch, yaw)
    uv = cam.project(P, rv, tv, cam.pinhole(F, CX, CY))
    rv0, tv0 = cam.pose_from_attitude(C, 0.0, 0.0, yaw)
    level = cam.project(P, rv0, tv0, cam.pinhole(F, CX, CY))
    np.testing.assert_allclose(rg.rectify_points(uv, F, CX, CY, roll, pitch), level, atol=1e-9)


def test_pair_ranging_gradient_matches_finite_difference():
    A, B, C, uv, _, _ = scene(1, 0.1, 0.05)
    fn = lambda p: pair_j(A, B, p[0], p[1], F, CX, CY, 0.1, 0.05, variant="paper").EF
    g = jax.grad(fn)(jnp.asarray(uv))
    eps = 1e-4
    fd = np.zeros_like(uv)
    for idx in np.ndindex(uv.shape):
        e = np.zeros_like(uv)
        e[idx] = eps
        fd[idx] = (fn(uv + e) - fn(uv - e)) / (2 * eps)
    np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-10)

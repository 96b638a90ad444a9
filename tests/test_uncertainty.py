"""occjax.uncertainty: model vs OpenCV, MAP, Laplace vs CRLB vs finite differences of OpenCV,
emcee vs the linearised Gaussian posterior, chain-length warning, eq. (19) anchors."""

import warnings

import cv2
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from occjax import geometry as camera
from occjax.geometry.ranging import all_pairs
from occjax.geometry.trilateration import eq19_weights
from occjax.uncertainty import (
    ChainWarning,
    crlb,
    foot_points,
    laplace,
    make_frame,
    map_estimate,
    sample_posterior,
)
from occjax.uncertainty.model import project, rotation_wc
from occjax.uncertainty.synthetic import grid_leds, make_truth, noisy_frame

CASES = [
    # n_leds, camera centre, roll, pitch, yaw
    (3, [0.2, -0.1, 0.5], 0.05, -0.03, 0.4),
    (4, [-0.3, 0.4, 0.0], -0.1, 0.08, -2.0),
    (4, [0.3, 0.0, 1.0], 0.15, 0.0, 2.9),  # same N as case 1: shares compilations (test time)
]


def _assert_cov_close(a, b, tol):
    """Covariances equal to ``tol`` in units of the standard deviations of ``b``."""
    s = np.sqrt(np.diag(np.asarray(b)))
    s = np.where(s > 1e-9 * s.max(), s, 1.0)  # constant components (e.g. E_x on a line x = const)
    np.testing.assert_allclose(np.asarray(a) / np.outer(s, s), np.asarray(b) / np.outer(s, s), atol=tol)


def _frame(case, seed=0, **noise):
    n, C, r, p, y = case
    tr = make_truth(C, r, p, y, 600.0)
    leds = grid_leds(n, 0.6, 2.5)
    return tr, leds, noisy_frame(jax.random.PRNGKey(seed), tr, leds, **noise)


@pytest.mark.parametrize("seed", range(3))
def test_projection_matches_cv2(seed):
    rng = np.random.default_rng(seed)
    theta = np.r_[rng.normal(size=3) * 0.3, rng.normal(size=3) * 0.2, 500 + 200 * rng.random()]
    R0 = np.asarray(camera.attitude_to_R_wc(*rng.normal(size=3) * 0.3))
    leds = grid_leds(5, 0.5, 2.5)
    R_wc = np.asarray(rotation_wc(jnp.asarray(theta), jnp.asarray(R0)))
    R_cw = R_wc.T
    K = np.array([[theta[6], 0, 400.0], [0, theta[6], 300.0], [0, 0, 1]])
    ref, _ = cv2.projectPoints(leds, cv2.Rodrigues(R_cw)[0], -R_cw @ theta[:3], K, None)
    d = make_frame(np.zeros((len(leds), 2)), leds, principal_px=(400.0, 300.0), f_prior_px=600.0, R0_wc=R0)
    ours = project(jnp.asarray(theta), d)
    np.testing.assert_allclose(ours, ref[:, 0], atol=1e-9)


@pytest.mark.parametrize("case", CASES)
def test_map_recovers_noise_free_pose(case):
    tr, leds, d = _frame(case, sigma_px=1e-6, sigma_gyro_rad=1e-3, sigma_f_px=1e5)
    # noise-free image and gyroscope, a 20 px off focal guess with a nearly flat prior
    d = eqx.tree_at(lambda x: (x.obs.imu_rp_rad, x.obs.focal_prior_px), d, (tr.rpy[:2], tr.f + 20.0))
    R_cw = tr.R_wc.T
    uv = camera.project(jnp.asarray(leds), camera.so3_log(R_cw), -R_cw @ tr.C, camera.pinhole(tr.f, 400.0, 300.0))
    d = eqx.tree_at(lambda x: x.obs.uv_px, d, uv)
    m = map_estimate(d)
    assert bool(m.ok)
    np.testing.assert_allclose(m.theta[:3], tr.C, atol=1e-6)
    np.testing.assert_allclose(m.theta[6], tr.f, rtol=1e-7)
    np.testing.assert_allclose(m.R_wc, tr.R_wc, atol=1e-8)


def _fd_fisher_cv2(tr, leds, sigma_px, sigma_gyro, sigma_f, pp=(400.0, 300.0)):
    """Fisher information of (C, omega, f) by central differences of cv2.projectPoints and of
    camera.R_wc_to_attitude: independent of occjax.uncertainty's model code."""
    R0 = np.asarray(tr.R_wc)

    def h(theta):
        R_wc = R0 @ cv2.Rodrigues(theta[3:6])[0]
        R_cw = R_wc.T
        K = np.array([[theta[6], 0, pp[0]], [0, theta[6], pp[1]], [0, 0, 1]])
        uv, _ = cv2.projectPoints(leds, cv2.Rodrigues(R_cw)[0], -R_cw @ theta[:3], K, None)
        roll, pitch, _ = camera.R_wc_to_attitude(jnp.asarray(R_wc))
        att = np.array([float(roll), float(pitch)]) / sigma_gyro
        return np.r_[uv[:, 0].ravel() / sigma_px, att, theta[6] / sigma_f]

    th = np.r_[np.asarray(tr.C), np.zeros(3), float(tr.f)]
    steps = np.r_[np.full(6, 1e-6), 1e-4]
    J = np.column_stack([(h(th + e) - h(th - e)) / (2 * e[k]) for k, e in enumerate(np.diag(steps))])
    return J.T @ J


@pytest.mark.parametrize("case", CASES)
def test_crlb_matches_finite_difference_fisher_of_opencv(case):
    tr, leds, d = _frame(case, sigma_px=0.7, sigma_gyro_rad=0.01, sigma_f_px=25.0)
    pairs = jnp.asarray(all_pairs(len(leds)))
    bound = crlb(d, tr.C, tr.R_wc, tr.f, pairs)
    cov_fd = np.linalg.inv(_fd_fisher_cv2(tr, leds, 0.7, 0.01, 25.0))
    _assert_cov_close(bound.cov_theta, cov_fd, 1e-4)
    pm, pc = bound.block("position")
    _assert_cov_close(pc, cov_fd[:3, :3], 1e-4)


@pytest.mark.parametrize("case", CASES)
def test_laplace_converges_to_crlb_at_tiny_noise(case):
    tr, leds, d = _frame(case, seed=4, sigma_px=1e-4, sigma_gyro_rad=1e-5, sigma_f_px=0.01)
    pairs = jnp.asarray(all_pairs(len(leds)))
    m = map_estimate(d)
    lap, bound = laplace(d, m, pairs), crlb(d, tr.C, tr.R_wc, tr.f, pairs)
    _assert_cov_close(lap.cov, bound.cov, 1e-3)


def test_laplace_differs_from_crlb_at_large_noise():
    """The test above can fail: at a long range with few LEDs the linearisation point matters."""
    tr, leds, d = _frame((3, [0.3, 0.2, -4.0], 0.1, 0.0, 0.3), seed=1, sigma_px=3.0, sigma_f_px=60.0)
    pairs = jnp.asarray(all_pairs(3))
    m = map_estimate(d)
    lap, bound = laplace(d, m, pairs), crlb(d, tr.C, tr.R_wc, tr.f, pairs)
    assert np.max(np.abs(lap.std("position") / bound.std("position") - 1)) > 1e-2


@pytest.mark.parametrize("case", CASES[:2])
def test_emcee_matches_linearised_gaussian_posterior(case):
    """Small noise: the posterior is Gaussian to first order, so emcee's mean/cov must match the
    Laplace Gaussian (itself checked against OpenCV finite differences above) within MC error."""
    tr, leds, d = _frame(case, seed=2, sigma_px=0.05, sigma_gyro_rad=0.002, sigma_f_px=5.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error", ChainWarning)
        res = sample_posterior(d, seed=3)
    assert res.converged and res.warning is None
    assert 0.05 < res.acceptance_fraction < 0.9
    n_eff = res.n_walkers * (res.n_steps - res.burn) / np.max(res.tau)
    pm, pc = res.laplace.block("position")
    sd = np.sqrt(np.diag(pc))
    # mean within 5 MC standard errors, std within 5 relative standard errors (~1/sqrt(2 n_eff))
    np.testing.assert_array_less(np.abs(res.position_mean - pm) / sd, 5 / np.sqrt(n_eff))
    np.testing.assert_allclose(np.sqrt(np.diag(res.position_cov)), sd, rtol=5 / np.sqrt(2 * n_eff))
    corr = res.position_cov / np.outer(np.sqrt(np.diag(res.position_cov)), np.sqrt(np.diag(res.position_cov)))
    np.testing.assert_allclose(corr, pc / np.outer(sd, sd), atol=0.1)
    np.testing.assert_allclose(res.focal_std, res.laplace.std("focal")[0], rtol=5 / np.sqrt(2 * n_eff))


def test_chain_too_short_warns():
    tr, leds, d = _frame(CASES[0])
    with pytest.warns(ChainWarning, match="too short"):
        res = sample_posterior(d, n_steps=60)
    assert not res.converged and "too short" in res.warning


def test_adaptive_chain_reaches_50_tau_without_warning():
    tr, leds, d = _frame(CASES[1], seed=5)
    with warnings.catch_warnings():
        warnings.simplefilter("error", ChainWarning)
        res = sample_posterior(d, seed=1)
    assert res.n_steps >= 50 * np.max(res.tau)
    assert res.burn >= 2 * np.max(res.tau) - 1 and res.thin >= 1


@pytest.mark.parametrize("case", CASES)
def test_foot_points_are_paper_anchors(case):
    """E lies on AB and images (via OpenCV) to the foot of the perpendicular from the principal
    point onto the image line of A, B."""
    tr, leds, d = _frame(case)
    pairs = all_pairs(len(leds))
    theta = jnp.concatenate([tr.C, jnp.zeros(3), tr.f[None]])
    E = np.asarray(foot_points(theta, eqx.tree_at(lambda x: x.R0_wc, d, tr.R_wc), jnp.asarray(pairs)))
    R_cw = np.asarray(tr.R_wc).T
    K = np.array([[600.0, 0, 400.0], [0, 600.0, 300.0], [0, 0, 1]])
    proj = lambda X: cv2.projectPoints(np.asarray(X, float), cv2.Rodrigues(R_cw)[0], -R_cw @ np.asarray(tr.C), K, None)[
        0
    ][:, 0]
    uvE, uvL = proj(E), proj(leds)
    p = np.array([400.0, 300.0])
    for k, (i, j) in enumerate(pairs):
        A, B = leds[i], leds[j]
        np.testing.assert_allclose(np.linalg.norm(np.cross(E[k] - A, B - A)), 0, atol=1e-9)
        a, b = uvL[i], uvL[j]
        foot = a + np.dot(p - a, b - a) / np.dot(b - a, b - a) * (b - a)
        np.testing.assert_allclose(uvE[k], foot, atol=1e-6)


def test_eq19_weights_and_posterior_sigmas():
    tr, leds, d = _frame(CASES[1], seed=7)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ChainWarning)
        res = sample_posterior(d, seed=0)
    np.testing.assert_allclose(res.sigma_distance, res.draws["pair_range"].std(0))
    np.testing.assert_allclose(res.sigma_x, res.draws["anchor"][..., 0].std(0))
    w = 1 / np.sqrt(res.sigma_distance**2 + res.sigma_x**2 + res.sigma_y**2)
    np.testing.assert_allclose(res.weights, w)
    np.testing.assert_allclose(eq19_weights(3.0, np.array([4.0, 0.0])), 0.2)
    # samples agree with Laplace to ~10 % at this noise level (nearly Gaussian)
    np.testing.assert_allclose(res.sigma_distance, res.laplace.std("pair_range"), rtol=0.15)


def test_make_frame_validates():
    with pytest.raises(ValueError, match="leds_m"):
        make_frame(np.zeros((3, 2)), np.zeros((4, 3)), f_prior_px=600.0)
    with pytest.raises(ValueError, match="sigma_px"):
        make_frame(np.zeros((3, 2)), np.zeros((3, 3)), sigma_px=np.ones(4), f_prior_px=600.0)
    d = make_frame(np.zeros((3, 2)), np.ones((3, 3)), sigma_px=[1.0, 2.0, 3.0], f_prior_px=600.0)
    assert d.obs.cov_px.shape == (3, 2, 2) and float(d.obs.cov_px[2, 1, 1]) == 9.0

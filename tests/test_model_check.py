"""The model check of a fix (occjax.geometry.check): its statistics against independent references
(numpy / scipy on a linear model), and its p-values uniform when the data follow the model."""

import jax
import numpy as np
import pytest
from scipy import stats

from occjax.geometry.camera import pinhole, project
from occjax.geometry.check import check_residuals, check_solutions, chi2_sf, observations
from occjax.geometry.rotation import pose_from_attitude
from occjax.locate import Intrinsics, solve_frames

F, CX, CY, SIGMA_PX, SIGMA_IMU = 650.0, 399.5, 299.5, 0.3, np.deg2rad(0.5)


def test_chi2_sf_matches_scipy():
    x = np.array([0.0, 0.3, 4.0, 25.0, 300.0])
    for dof in (1, 2, 5, 17):
        np.testing.assert_allclose(chi2_sf(x, dof), stats.chi2.sf(x, dof), rtol=1e-10, atol=1e-300)
    assert np.isnan(chi2_sf(1.0, 0))


def test_block_statistics_of_a_linear_model_match_numpy():
    """r = (I - H) y for a random Jacobian: chi2, dof, per-LED and per-prior statistics equal a
    direct numpy computation with the hat matrix (pseudo-inverse of each block of I - H)."""
    rng = np.random.default_rng(0)
    n, k = 5, 7
    M = 2 * n + 3
    valid = np.ones(M, bool)
    valid[2 * 3 : 2 * 3 + 2] = False  # LED 3 masked
    valid[2 * n + 2] = False  # no focal prior
    J = rng.normal(size=(M, k)) * valid[:, None]
    y = rng.normal(size=M) * valid
    H = J @ np.linalg.pinv(J)
    r = (np.eye(M) - H) @ y
    got = check_residuals(r, J, valid, n)
    A = np.eye(M) - H
    assert np.isclose(got["chi2"], r @ r) and got["dof"] == valid.sum() - k
    np.testing.assert_allclose(got["p_value"], stats.chi2.sf(r @ r, valid.sum() - k), rtol=1e-9)
    for i in range(n):
        b = slice(2 * i, 2 * i + 2)
        if not valid[2 * i]:
            assert got["led_dof"][i] == 0 and got["led_stat"][i] == 0
            continue
        ref = r[b] @ np.linalg.pinv(A[b, b]) @ r[b]
        np.testing.assert_allclose(got["led_stat"][i], ref, rtol=1e-8)
        assert got["led_dof"][i] == 2
    b = slice(2 * n, 2 * n + 2)
    np.testing.assert_allclose(got["imu_stat"], r[b] @ np.linalg.pinv(A[b, b]) @ r[b], rtol=1e-8)
    assert got["focal_dof"] == 0 and np.isnan(got["focal_p"])


def test_a_block_without_redundancy_cannot_be_tested():
    """A prior that alone determines a parameter (its J row is the only one in that column) has
    redundancy 0: its residual is 0 whatever its error and the check says dof 0."""
    n, k = 3, 2
    M = 2 * n + 3
    J = np.zeros((M, k))
    J[: 2 * n, 0] = 1.0  # the LEDs see parameter 0 only
    J[2 * n + 2, 1] = 1.0  # the focal prior alone sees parameter 1
    valid = np.ones(M, bool)
    valid[2 * n : 2 * n + 2] = False
    r = np.zeros(M)
    r[: 2 * n] = np.array([1.0, -1.0, 0.5, -0.5, 0.2, -0.2])
    got = check_residuals(r, J, valid, n)
    assert got["focal_dof"] == 0 and got["dof"] == 2 * n - 1


def _frames(rng, n_frames, n_leds=4, sigma_px=SIGMA_PX):
    """Random poses below a ceiling, LED centres with ``sigma_px`` noise, IMU with SIGMA_IMU noise."""
    leds = np.stack(
        [
            rng.uniform(-1, 1, (n_frames, n_leds)),
            rng.uniform(-1, 1, (n_frames, n_leds)),
            np.full((n_frames, n_leds), 3.0),
        ],
        -1,
    )
    C = np.stack(
        [rng.uniform(-0.3, 0.3, n_frames), rng.uniform(-0.3, 0.3, n_frames), rng.uniform(0.8, 1.5, n_frames)], -1
    )
    roll, pitch, yaw = (rng.uniform(-a, a, n_frames) for a in (0.3, 0.3, 3.0))
    rv, tv = pose_from_attitude(C, roll, pitch, yaw)
    uv = np.asarray(jax.vmap(lambda L, r, t: project(L, r, t, pinhole(F, CX, CY)))(leds, rv, tv))
    uv = uv + rng.normal(0, sigma_px, uv.shape)
    imu = np.stack([roll, pitch], -1) + rng.normal(0, SIGMA_IMU, (n_frames, 2))
    return uv, leds, np.ones((n_frames, n_leds), bool), imu, np.full(n_frames, SIGMA_IMU), C


@pytest.fixture(scope="module")
def simulated():
    """512 frames solved by locate's solver (f known, IMU) and checked at alpha = 0.05."""
    rng = np.random.default_rng(2024)
    uv, leds, mask, imu, isig, C = _frames(rng, 512)
    intr = Intrinsics(F, CX, CY, "test")
    sol = solve_frames(uv, leds, mask, intr, imu, isig, pixel_sigma=SIGMA_PX)
    obs = observations(uv, leds, mask, SIGMA_PX, imu, isig)
    chk, _ = check_solutions(sol["position"], sol["rvec"], sol["focal"], sol["cx"], sol["cy"], obs, alpha=0.05)
    ok = np.asarray(sol["status"]) == "ok"
    assert ok.mean() > 0.99
    return chk, ok


def test_p_values_are_uniform_when_the_data_follow_the_model(simulated):
    """KS tests of the global, IMU and per-LED p-values against U(0, 1) on simulated frames."""
    chk, ok = simulated
    assert np.all(chk.dof[ok] == 4)  # 4 LEDs x 2 + 2 IMU - 6 pose
    for p in (chk.p_value[ok], chk.imu_p[ok], chk.led_p[ok].ravel()):
        assert stats.kstest(p, "uniform").pvalue > 1e-3


def test_false_alarm_rate_is_alpha_when_the_data_follow_the_model(simulated):
    """At alpha = 0.05 (Bonferroni over the global and IMU tests) the flagged share is <= alpha and
    close to it (the two tests are dependent, so slightly below)."""
    chk, ok = simulated
    n = ok.sum()
    rate = 1 - chk.passed[ok].mean()
    sd = np.sqrt(0.05 * 0.95 / n)
    assert 0.05 - 0.02 - 4 * sd < rate < 0.05 + 4 * sd, rate


def test_an_outlier_led_and_a_wrong_imu_fail_their_own_tests():
    rng = np.random.default_rng(7)
    uv, leds, mask, imu, isig, C = _frames(rng, 64)
    uv[:32, 1] += 5.0  # LED 1 off by 5 px (17 sigma)
    imu[32:] += np.deg2rad(5.0)  # IMU off by 5 deg (10 sigma)
    intr = Intrinsics(F, CX, CY, "test")
    sol = solve_frames(uv, leds, mask, intr, imu, isig, pixel_sigma=SIGMA_PX)
    obs = observations(uv, leds, mask, SIGMA_PX, imu, isig)
    chk, _ = check_solutions(sol["position"], sol["rvec"], sol["focal"], sol["cx"], sol["cy"], obs)
    # 4 LEDs leave 4 dof: in some geometries the pose absorbs most of one LED's error (its
    # redundancy is small), so not every frame can show it
    flagged = ~chk.passed[:32]
    assert flagged.mean() > 0.85
    assert np.mean(np.argmax(chk.led_stat[:32][flagged], 1) == 1) > 0.85
    assert np.all(chk.imu_p[32:] < 1e-6) and not chk.passed[32:].any()


def test_chi2_median_matches_scipy():
    from occjax.geometry.check import chi2_median

    dof = np.array([1, 2, 4, 9, 30])
    np.testing.assert_allclose(chi2_median(dof), stats.chi2.median(dof), rtol=1e-9)


def test_variance_factor_is_robust_and_applied_only_when_significant():
    from occjax.geometry.check import variance_factor

    rng = np.random.default_rng(3)
    dof = rng.integers(2, 9, 200)
    good = stats.chi2.rvs(dof, random_state=rng)
    assert variance_factor(good, dof)[0] == 1.0  # the model holds: nothing to scale
    s2, p = variance_factor(2.5 * good, dof)
    assert 2.0 < s2 < 3.1 and p < 1e-3
    spoilt = 2.5 * good
    spoilt[:60] *= 1e4  # 30 % faulty frames hardly move the median
    assert abs(variance_factor(spoilt, dof)[0] / s2 - 1) < 0.5
    assert variance_factor(good[:5] * 10, dof[:5])[0] == 1.0  # too few frames to say


def test_p_values_are_uniform_with_per_led_covariances():
    """Anisotropic per-LED centre covariances (sigma 0.1-1 px, random orientation, as the decoder's
    ``center_cov_px2``): solved by the joint solver and checked with the same covariances, the
    global p-values are uniform; checked with one scalar sigma instead (the rms of the same noise)
    they are not."""
    from occjax.geometry.observations import make_observations
    from occjax.geometry.solve import JointSolver
    from occjax.geometry.status import Status

    rng = np.random.default_rng(11)
    n = 256
    uv, leds, mask, imu, isig, _ = _frames(rng, n, sigma_px=0.0)
    s = rng.uniform(0.1, 1.0, (n, 4, 2))
    a = rng.uniform(0, np.pi, (n, 4))
    Rt = np.stack([np.stack([np.cos(a), -np.sin(a)], -1), np.stack([np.sin(a), np.cos(a)], -1)], -2)
    cov = Rt @ (s[..., :, None] * np.eye(2) * s[..., None, :]) @ np.swapaxes(Rt, -1, -2)
    uv = uv + np.einsum("fnij,fnj->fni", np.linalg.cholesky(cov), rng.normal(size=(n, 4, 2)))
    obs = make_observations(uv, leds, mask, cov_px=cov, imu_rp_rad=imu, imu_sigma_rad=isig)
    cam = jax.tree_util.tree_map(lambda x: np.broadcast_to(x, (64,)), pinhole(F, CX, CY))
    solver = JointSolver(estimate_focal=False, focal_init="given")
    parts = [  # chunks of 64 frames: the shape locate compiles (and caches)
        solver.solve_batch(jax.tree_util.tree_map(lambda x, k=k: x[k : k + 64], obs), cam) for k in range(0, n, 64)
    ]
    pos, rvec, status = (
        np.concatenate([np.asarray(getattr(p, f)) for p in parts]) for f in ("position_m", "rvec", "status")
    )
    ok = status == Status.ok
    assert ok.mean() > 0.98
    args = (pos, rvec, np.full(n, F), np.full(n, CX), np.full(n, CY))
    chk, _ = check_solutions(*args, observations(uv, leds, mask, cov, imu, isig))
    assert np.all(chk.dof[ok] == 4)
    assert stats.kstest(chk.p_value[ok], "uniform").pvalue > 1e-3
    scalar = float(np.sqrt(np.mean(s**2)))
    chk_s, _ = check_solutions(*args, observations(uv, leds, mask, scalar, imu, isig))
    assert stats.kstest(chk_s.p_value[ok], "uniform").pvalue < 1e-3

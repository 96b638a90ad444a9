"""Joint pose + focal solver against OpenCV, Monte Carlo vs the CRLB, gradients vs finite differences.

Every scene is padded to N_PAD LEDs (mask) so that one compilation serves all cases of a config.
"""

import cv2
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from occjax import geometry as cam
from occjax.geometry import STATUS, crlb
from occjax.geometry.solve import solve_batch, solve_frame

F, CX, CY = 600.0, 400.0, 300.0
K = np.array([[F, 0, CX], [0, F, CY], [0, 0, 1.0]])
N_PAD = 8
B_MC = 256


def scene(seed, n=6, tilt=0.15, height=2.0, spread=1.0):
    """Ceiling LEDs at z = 3 m, camera `height` m below, random tilt up to `tilt` rad, any yaw."""
    rng = np.random.default_rng(seed)
    leds = np.c_[rng.uniform(-spread, spread, (n, 2)), np.full(n, 3.0)]
    C = np.array([*rng.uniform(-0.3, 0.3, 2), 3.0 - height])
    roll, pitch = rng.uniform(-tilt, tilt, 2)
    yaw = rng.uniform(-np.pi, np.pi)
    rvec, tvec = (np.asarray(v) for v in cam.pose_from_attitude(C, roll, pitch, yaw))
    uv = cv2.projectPoints(leds, rvec, tvec, K, None)[0].reshape(-1, 2)
    return dict(leds=leds, uv=uv, C=C, rvec=rvec, tvec=tvec, rp=(roll, pitch))


def pad(x, fill=0.0):
    out = np.full((N_PAD,) + x.shape[1:], fill)
    out[: len(x)] = x
    return out


def mask(n):
    return np.arange(N_PAD) < n


@pytest.mark.parametrize("n,tilt", [(4, 0.1), (6, 0.3), (8, 0.0), (5, 0.5)])
def test_known_focal_matches_solvepnp_noise_free(n, tilt):
    s = scene(n * 10 + int(tilt * 10), n, tilt)
    sol = solve_frame(pad(s["uv"], 1e4), pad(s["leds"]), mask(n), focal_px=F, cx=CX, cy=CY)
    assert sol.status_str == "ok"
    for flag in (cv2.SOLVEPNP_SQPNP, cv2.SOLVEPNP_ITERATIVE):
        ok, rv, tv = cv2.solvePnP(s["leds"], s["uv"], K, None, flags=flag)
        if flag == cv2.SOLVEPNP_ITERATIVE:
            ok, rv, tv = cv2.solvePnP(s["leds"], s["uv"], K, None, rv, tv, True, flags=flag)
        # relative to the vector norm (SQPNP itself is ~1e-8 off the truth)
        assert np.linalg.norm(np.asarray(sol.rvec) - rv.ravel()) <= 1e-6 * np.linalg.norm(rv)
        assert np.linalg.norm(np.asarray(sol.tvec) - tv.ravel()) <= 1e-6 * np.linalg.norm(tv)
    np.testing.assert_allclose(sol.rvec, s["rvec"], atol=1e-10)
    np.testing.assert_allclose(sol.position_m, s["C"], atol=1e-10)


def _rms(leds, uv, rv, tv):
    pr = cv2.projectPoints(leds, rv, tv, K, None)[0].reshape(-1, 2)
    return np.sqrt(np.mean(np.sum((pr - uv) ** 2, 1)))


@pytest.mark.parametrize("seed", range(4))
def test_noisy_reprojection_no_worse_than_opencv(seed):
    n = 4 + seed
    s = scene(100 + seed, n, 0.3)
    uv = s["uv"] + np.random.default_rng(seed).normal(0, 1.0, s["uv"].shape)
    sol = solve_frame(pad(uv, 1e4), pad(s["leds"]), mask(n), focal_px=F, cx=CX, cy=CY)
    ours = _rms(s["leds"], uv, np.asarray(sol.rvec), np.asarray(sol.tvec))
    np.testing.assert_allclose(ours, float(sol.rms_px) / np.sqrt(2) * np.sqrt(2), rtol=1e-9)
    for flag in (cv2.SOLVEPNP_SQPNP, cv2.SOLVEPNP_ITERATIVE):
        ok, rv, tv = cv2.solvePnP(s["leds"], uv, K, None, flags=flag)
        assert ours <= _rms(s["leds"], uv, rv, tv) + 1e-9


@pytest.mark.parametrize("n,tilt", [(4, 0.3), (6, 0.4), (8, 0.25)])
def test_unknown_focal_recovered_noise_free(n, tilt):
    s = scene(7 * n, n, tilt)
    sol = solve_frame(pad(s["uv"], 1e4), pad(s["leds"]), mask(n), cx=CX, cy=CY, imu_rp=s["rp"])
    assert sol.status_str == "ok"
    np.testing.assert_allclose(sol.focal_px, F, rtol=1e-7)
    np.testing.assert_allclose(sol.position_m, s["C"], atol=1e-7)


def test_status_too_few_and_level_degeneracy():
    s = scene(1, 2, 0.1)
    sol = solve_frame(pad(s["uv"], 1e4), pad(s["leds"]), mask(2), cx=CX, cy=CY)
    assert sol.status_str == "too_few_leds"
    # exactly level camera, coplanar LEDs, focal free, no prior: f and depth are not separable
    s = scene(2, 6, 0.0)
    sol = solve_frame(pad(s["uv"], 1e4), pad(s["leds"]), mask(6), cx=CX, cy=CY)
    assert sol.status_str == "ill_conditioned"
    fim = crlb.fisher_information(s["C"], s["rvec"], F, s["leds"], cx=CX, cy=CY)
    assert np.linalg.cond(np.asarray(fim)) > 1e12


def test_batch_with_padding_equals_frames():
    cases = [scene(200 + k, 4 + k % 5, 0.3) for k in range(B_MC)]
    uv = np.stack([pad(c["uv"], 1e4) for c in cases])
    L = np.stack([pad(c["leds"]) for c in cases])
    m = np.stack([mask(4 + k % 5) for k in range(B_MC)])
    rp = np.array([c["rp"] for c in cases])
    bat = solve_batch(uv, L, m, cx=CX, cy=CY, imu_rp=rp)  # same shape as the MC test: one compilation
    assert bat.position_m.shape == (B_MC, 3) and bat.cov.shape == (B_MC, 7, 7)
    assert np.all(np.asarray(bat.status) == 0)
    np.testing.assert_allclose(bat.position_m, np.array([c["C"] for c in cases]), atol=1e-6)
    for k in range(0, B_MC, 50):
        one = solve_frame(uv[k], L[k], m[k], cx=CX, cy=CY, imu_rp=rp[k])
        np.testing.assert_allclose(bat.position_m[k], one.position_m, atol=1e-9)
        assert STATUS[int(bat.status[k])] == one.status_str


def test_robust_loss_rejects_outlier():
    s = scene(5, 8, 0.3)
    uv = s["uv"] + np.random.default_rng(0).normal(0, 0.3, s["uv"].shape)
    uv[2] += [40.0, -30.0]
    plain = solve_frame(uv, s["leds"], focal_px=F, cx=CX, cy=CY)  # N = 8 = N_PAD
    rob = solve_frame(uv, s["leds"], focal_px=F, cx=CX, cy=CY, robust="cauchy", robust_scale_px=1.0)
    e_plain = np.linalg.norm(np.asarray(plain.position_m) - s["C"])
    e_rob = np.linalg.norm(np.asarray(rob.position_m) - s["C"])
    assert e_rob < 0.25 * e_plain


def test_gradient_through_solve_matches_finite_difference():
    """Implicit adjoint through LM (focal estimated, IMU priors) vs central differences."""
    s = scene(11, 6, 0.3)
    uv0 = pad(s["uv"] + np.random.default_rng(1).normal(0, 0.5, s["uv"].shape), 1e4)
    rp, L, m = s["rp"], pad(s["leds"]), mask(6)

    def pos(uv):
        return solve_frame(uv, L, m, cx=CX, cy=CY, imu_rp=rp).position_m

    J = np.asarray(jax.jacfwd(pos)(jnp.asarray(uv0)))  # (3, N, 2)
    assert np.all(J[:, 6:] == 0)  # masked LEDs do not influence the solution
    eps = 1e-4
    rng = np.random.default_rng(2)
    for _ in range(3):
        d = rng.normal(size=uv0.shape) * mask(6)[:, None]
        fd = (np.asarray(pos(uv0 + eps * d)) - np.asarray(pos(uv0 - eps * d))) / (2 * eps)
        np.testing.assert_allclose(np.einsum("knj,nj->k", J, d), fd, rtol=1e-4, atol=1e-4 * np.abs(fd).max())


def test_monte_carlo_covariance_matches_crlb():
    """Small MC (256 trials, focal estimated, IMU priors): position MSE vs the CRLB trace; Laplace
    covariance vs the CRLB (the >= 1000-trial study per scenario: scripts/geometry_efficiency.py)."""
    focal_known = False
    s = scene(21, 6, 0.35, height=1.5)
    sigma, imu_sigma = 0.5, np.deg2rad(0.5)
    rng = np.random.default_rng(3)
    uv = s["uv"][None] + rng.normal(0, sigma, (B_MC,) + s["uv"].shape)
    rp = np.asarray(s["rp"])[None] + rng.normal(0, imu_sigma, (B_MC, 2))
    kw = dict(cx=CX, cy=CY, pixel_sigma=sigma, imu_rp=rp, imu_sigma_rad=imu_sigma)
    bat = solve_batch(uv, s["leds"], focal_px=F if focal_known else None, **kw)
    assert np.all(np.asarray(bat.status) == 0)
    err = np.asarray(bat.position_m) - s["C"]
    fim = crlb.fisher_information(
        s["C"],
        s["rvec"],
        F,
        s["leds"],
        cx=CX,
        cy=CY,
        pixel_sigma=sigma,
        imu_sigma=imu_sigma,
        estimate_focal=not focal_known,
    )
    bound = np.asarray(crlb.crlb(fim))[3:6, 3:6]
    mse, tr_bound = np.mean(np.sum(err**2, 1)), np.trace(bound)
    # sampling error of a 256-trial MSE is ~ 10-15 %: accept 0.75 .. 1.3
    assert 0.75 < mse / tr_bound < 1.3, (mse, tr_bound)
    lap = np.mean(np.asarray(bat.cov)[:, 3:6, 3:6], 0)
    np.testing.assert_allclose(np.trace(lap), tr_bound, rtol=0.1)


def test_pad_frames_shapes_and_mask():
    from occjax.geometry.padding import pad_frames

    uv, L, m = pad_frames([np.zeros((3, 2)), np.ones((5, 2))], [np.zeros((3, 3)), np.ones((5, 3))])
    assert uv.shape == (2, 8, 2) and L.shape == (2, 8, 3)
    assert m.sum(1).tolist() == [3, 5]
    with pytest.raises(ValueError):
        pad_frames([np.zeros((9, 2))], [np.zeros((9, 3))], n_max=8)

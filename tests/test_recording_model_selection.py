"""The recording model's choice between motion models compares likelihoods of the same data: an
LED a fit rejects counts as a residual at the rejection threshold (occjax.geometry.recording
``_m2loglik``). Before, a rejected LED simply left the likelihood, so a model gained by rejecting
what it could not explain (on the walking camera of paper-walk the static model rejected 63 of
447 decoded LEDs and was chosen: 38 mm median error on 3 ok frames, against 11 mm and 65 ok
frames with the rolling-shutter model; docs/recording-model.md)."""

from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

from occjax.geometry.recording import LED_TEST_CHI2, solve_recording
from occjax.geometry.rotation import so3_exp
from occjax.geometry.solve import solve_batch
from occjax.testing.sim_truth import noisy_outlines, still_camera_with_outliers

SIGMA = 0.05  # px


@pytest.fixture(scope="module")
def still():
    """A still camera (paper-table3, 40 frames of 4 LEDs, the simulator's outline centres + 0.05
    px, an IMU with 0.3 deg noise), one LED of every other frame pushed 2.5 px off (gross: the
    w-test rejects it)."""
    _, obs, uv, uv_bad, bad, common = still_camera_with_outliers(SIGMA)
    mask = obs["mask"]
    cov = np.broadcast_to(SIGMA**2 * np.eye(2), mask.shape + (2, 2))
    with_outliers = solve_recording(uv_bad, cov, obs["world"], mask, **common)
    without = solve_recording(uv, cov, obs["world"], mask & ~bad, **common)
    return bad, with_outliers, without


def test_a_rejected_led_counts_at_the_threshold(still):
    """The same clean LEDs, once with gross outliers the fit rejects and once with those LEDs
    left out by the caller: the fits agree, and the likelihoods differ by the outliers' value at
    the threshold (LED_TEST_CHI2 + 2 log sigma_0^2 each), not by nothing."""
    bad, a, b = still
    assert np.array_equal(a.rejected_leds, bad)  # every outlier, and only they, rejected
    np.testing.assert_allclose(a.position_m, b.position_m, atol=1e-6)
    np.testing.assert_allclose(a.pixel_factor, b.pixel_factor, rtol=1e-3)
    k = int(bad.sum())
    want = k * (LED_TEST_CHI2 + 2 * np.log(b.pixel_factor**2))
    got = a.loglik["static"] - b.loglik["static"]
    np.testing.assert_allclose(got, want, rtol=1e-3, atol=0.05)


def test_a_walking_camera_with_a_noisy_imu_chooses_the_rolling_shutter_model():
    """paper-walk's walking camera (the simulator's outline centres, each at its own line's time,
    + 0.03 px), 2-3 LEDs a frame and an IMU with 1 deg of noise: the static model can only reject
    the LEDs that show the motion, which shrinks its noise estimates; compared at common noise
    levels over the same LEDs (``_common_chi2``) the rolling-shutter model is chosen, and its
    fixes cover the truth. (On this simulation the profile likelihood chooses it too: -2 log L
    -1227 against 2236; on paper-walk's decode with the same IMU it chose the static model, 62 LEDs
    rejected, 4 frames ok 22 mm off: docs/recording-model.md.)"""
    n, N, s = 60, 6, 0.03
    sim, obs, uv, rng = noisy_outlines("paper-walk", n, N, s, seed=3)
    cam, tr, mask = sim.camera, sim.trajectory, obs["mask"]
    deg = np.pi / 180
    imu = np.stack([tr.roll, tr.pitch, tr.yaw], -1) + np.array([-1.0, 1.0, -5.0]) * deg
    imu = imu + rng.normal(0, 1, (n, 3)) * np.array([1.0, 1.0, 2.0]) * deg
    init = solve_batch(uv, obs["world"], mask, focal_px=cam.fx, pixel_sigma=s, cx=cam.cx, cy=cam.cy)
    R0 = np.asarray(so3_exp(jnp.asarray(np.nan_to_num(init.rvec))))
    C0 = np.nan_to_num(np.asarray(init.position_m), nan=0.0) + np.where(np.isfinite(init.position_m), 0.0, tr.position_m[:n])
    sol = solve_recording(
        uv, np.broadcast_to(s**2 * np.eye(2), mask.shape + (2, 2)), obs["world"], mask, radius_m=obs["radius"],
        R0=R0, C0=C0, t_s=sim.t_frames, focal_px=cam.fx, cx=cam.cx, cy=cam.cy, imu=imu,
        imu_has=np.ones((n, 2), bool), readout_axis=cam.readout_axis, row_time_s=cam.row_time_s,
        exposure_s=cam.exposure_s, motion="auto",
    )  # fmt: skip
    assert sol.motion == "rolling-shutter", sol.loglik
    ok = sol.status == 0
    assert ok.sum() > n // 2
    z = (sol.position_m[ok] - tr.position_m[:n][ok]) / sol.sigma_position_m[ok]
    assert np.mean(np.abs(z) < 1.96) > 0.85, z


def test_lm_started_at_its_own_minimum_stops_at_once_as_converged(monkeypatch):
    """The recording's LM restarted at its own solution (as _fit_variances' final polish does)
    stops at its first step as converged: at the minimum a Gauss-Newton step changes chi2 only by
    rounding, either way, and that is convergence. Before 7ba18ea a step that rounding made raise
    chi2 was rejected and the damping raised until the steps vanished (14 iterations on this
    scene; where the damping reached 1e9 first, the fit was reported not converged)."""
    import occjax.geometry.recording as recording

    fits, real = [], recording._fit_variances

    def spy(*a, **k):
        fits.append(real(*a, **k))
        return fits[-1]

    monkeypatch.setattr(recording, "_fit_variances", spy)
    sim, obs, uv, _ = noisy_outlines("paper-table3", 40, 8, SIGMA, seed=5)
    cam, mask = sim.camera, obs["mask"]
    init = solve_batch(uv, obs["world"], mask, focal_px=cam.fx, pixel_sigma=SIGMA, cx=cam.cx, cy=cam.cy)
    solve_recording(
        uv, np.broadcast_to(SIGMA**2 * np.eye(2), mask.shape + (2, 2)), obs["world"], mask,
        radius_m=obs["radius"], R0=np.asarray(so3_exp(jnp.asarray(init.rvec))), C0=np.asarray(init.position_m),
        t_s=sim.t_frames, focal_px=cam.fx, cx=cam.cx, cy=cam.cy, motion="auto",
    )  # fmt: skip
    assert fits
    for res in fits:
        st = recording.levenberg_marquardt(res["X"], res["theta"], res["data"], res["weights"])
        assert bool(st.converged) and int(st.it) <= 3, (bool(st.converged), int(st.it), float(st.lam))


def test_the_motion_models_are_compared_at_common_noise_levels_not_each_at_its_own(monkeypatch):
    """paper-walk's decoded LED centres (200 frames, 2-3 LEDs each, 0.3 m/s walk, rolling shutter;
    the decoder's centres and covariances and locate's start poses, stored in
    tests/data/paper_walk_b1n1_decoded.npz) with an IMU of 1 deg noise and (-1, 1, -5) deg offsets.
    Each model's profile likelihood at its own variance components (the scoring before a076bdd)
    prefers the static model: it rejects the LEDs that show the motion, and its pixel factor and
    IMU noise estimates shrink with them. At common noise levels (``_common_chi2``) the
    rolling-shutter model, which generated the data, is chosen, and its fixes cover the truth.
    With the old scoring monkeypatched back, the first assertion fails."""
    import occjax.geometry.recording as recording

    d = np.load(Path(__file__).parent / "data" / "paper_walk_b1n1_decoded.npz")
    seen = {}
    common = recording._common_chi2

    def spy(fits):
        seen["own"] = {k: float(v[1]["m2loglik"]) for k, v in fits.items()}
        seen["common"] = common(fits)
        return seen["common"]

    monkeypatch.setattr(recording, "_common_chi2", spy)
    sol = solve_recording(
        d["uv_px"], d["cov_px2"], d["leds_m"], d["mask"], radius_m=d["radius_m"], R0=d["R0"], C0=d["C0"],
        t_s=d["t_s"], focal_px=float(d["focal_px"]), cx=float(d["cx"]), cy=float(d["cy"]), imu=d["imu"],
        imu_has=d["imu_has"], readout_axis="rows", row_time_s=float(d["row_time_s"]),
        exposure_s=float(d["exposure_s"]), motion="auto",
    )  # fmt: skip
    own, com = seen["own"], seen["common"]
    assert sol.motion == "rolling-shutter", (own, com)
    assert own["static"] < own["rolling-shutter"], own  # the old scoring picks the wrong model here
    assert com["rolling-shutter"] < com["static"], com
    ok = sol.status == 0
    assert ok.sum() >= 50, ok.sum()
    z = (sol.position_m[ok] - d["truth_position_m"][ok]) / sol.sigma_position_m[ok]
    assert np.mean(np.abs(z) < 1.96) > 0.9, np.mean(np.abs(z) < 1.96, 0)

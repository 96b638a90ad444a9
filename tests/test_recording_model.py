"""The recording-level model (occjax.geometry.recording) on a synthetic recording with known truth:
the simulator's paper-walk camera (rolling-shutter motion) and LED map, the LED outline centres it
images plus Gaussian noise of a known covariance, and an IMU with a constant bias and white noise."""

import jax.numpy as jnp
import numpy as np
import pytest

from occjax.geometry.recording import solve_recording
from occjax.geometry.rotation import so3_exp
from occjax.geometry.solve import solve_batch

DEG = np.pi / 180
BIAS = np.array([0.6, -0.8, 3.0]) * DEG  # roll, pitch, yaw offsets of the IMU
NOISE = np.array([0.4, 1.0]) * DEG  # roll/pitch, yaw
PIXEL_SIGMA = 0.05


@pytest.fixture(scope="module")
def walk():
    from occjax.sim.simulation import Simulation
    from occjax.testing.sim_truth import outline_observations

    n = 40
    sim = Simulation("paper-walk", n_frames=n, seed=3)
    cam = sim.camera
    rng = np.random.default_rng(3)
    N = 8
    obs = outline_observations(sim, n, N)
    uv, world, mask, radius = obs["uv"], obs["world"], obs["mask"], obs["radius"]
    unit_noise = rng.normal(0, 1, uv.shape)
    tr = sim.trajectory
    truth_att = np.stack([tr.roll, tr.pitch, tr.yaw], -1)
    imu = truth_att + BIAS + rng.normal(0, 1, (n, 3)) * NOISE[[0, 0, 1]]
    init = solve_batch(uv, world, mask, focal_px=cam.fx, pixel_sigma=PIXEL_SIGMA, cx=cam.cx, cy=cam.cy)
    R0 = np.asarray(so3_exp(jnp.asarray(init.rvec)))
    common = dict(
        radius_m=radius, R0=R0, C0=np.asarray(init.position_m), t_s=sim.t_frames, focal_px=cam.fx, cx=cam.cx,
        cy=cam.cy, readout_axis=cam.readout_axis, row_time_s=cam.row_time_s, exposure_s=cam.exposure_s,
    )  # fmt: skip
    with_imu = dict(imu=imu, imu_has=np.ones((n, 2), bool))

    def solve(sigma_px, **kw):
        cov = np.broadcast_to(sigma_px**2 * np.eye(2), (n, N, 2, 2))
        return solve_recording(uv + sigma_px * unit_noise, cov, world, mask, **common, **kw)

    sols = {
        "auto": solve(PIXEL_SIGMA, **with_imu),
        "static": solve(PIXEL_SIGMA, **with_imu, motion="static"),
        "no_imu": solve(PIXEL_SIGMA, motion="rolling-shutter"),
        "noisy": solve(10 * PIXEL_SIGMA, **with_imu, motion="rolling-shutter"),
        "noisy_no_imu": solve(10 * PIXEL_SIGMA, motion="rolling-shutter"),
    }
    return sim, mask, sols


def _err(sim, sol):
    return np.linalg.norm(sol.position_m - sim.trajectory.position_m, axis=1)


def test_imu_bias_and_noise_are_estimated(walk):
    sim, mask, sols = walk
    s = sols["auto"]
    assert s.motion == "rolling-shutter" and np.all(s.status == 0)
    z = (s.bias_rad - BIAS) / s.sigma_bias_rad
    assert np.all(np.abs(z) < 2.0), z  # the acceptance: within 2 sigma of the simulator's
    assert np.all(s.sigma_bias_rad < np.array([0.15, 0.15, 0.4]) * DEG)
    np.testing.assert_allclose(s.sigma_imu_rad, NOISE, rtol=0.3)
    assert 0.8 < s.pixel_factor < 1.25


def test_rolling_shutter_model_and_its_covariance(walk):
    """Several px of read-out skew: the frame-as-an-instant model is cm off and calls the pixels
    tens of times noisier than they are; the rolling-shutter model is mm off, and its 95 %
    intervals cover the truth."""
    sim, mask, sols = walk
    rs, st = sols["auto"], sols["static"]
    assert np.median(_err(sim, rs)) < 0.2 * np.median(_err(sim, st))
    assert st.pixel_factor > 5 and rs.loglik["rolling-shutter"] < rs.loglik["static"]
    z = (rs.position_m - sim.trajectory.position_m) / rs.sigma_position_m
    assert np.mean(np.abs(z) < 1.96) > 0.88
    assert np.median(np.abs(z)) < 1.0


def test_imu_helps_and_does_not_drag(walk):
    """3-5 LEDs per frame. With 0.05 px centres vision fixes the tilt to ~0.05 deg, 8x better than
    the IMU: the biased IMU, its offsets estimated, does not pull the fixes off (RMS within 5 %).
    With 0.5 px centres the IMU carries about as much tilt information as vision, and helps."""
    sim, mask, sols = walk
    rms = lambda k: np.sqrt(np.mean(_err(sim, sols[k]) ** 2))
    assert rms("auto") <= 1.05 * rms("no_imu")
    assert rms("noisy") < 0.85 * rms("noisy_no_imu")
    assert np.all(np.isnan(sols["no_imu"].bias_rad))


def test_crlb_at_the_truth(walk):
    """crlb_at: the fit's own information at given poses. At the fit's poses it is the reported
    sigma (to rounding); at the simulator's truth within 10 % of it (the model is nearly linear at
    this noise), and the errors' RMS is that bound's (within 25 % over 40 frames x 3 axes)."""
    from occjax.geometry.recording import crlb_at
    from occjax.geometry.rotation import attitude_to_R_wc, so3_exp_np

    sim, mask, sols = walk
    s = sols["auto"]
    at_fit = crlb_at(s, so3_exp_np(s.rvec), s.position_m)
    np.testing.assert_allclose(at_fit, s.sigma_position_m, rtol=1e-6)
    tr = sim.trajectory
    R_true = np.stack([np.asarray(attitude_to_R_wc(r, p, y)).T for r, p, y in zip(tr.roll, tr.pitch, tr.yaw, strict=True)])
    bound = crlb_at(s, R_true, tr.position_m, BIAS)
    ratio = bound / s.sigma_position_m
    assert 0.9 < np.median(ratio) < 1.1 and np.all(np.abs(ratio - 1) < 0.3), ratio
    e = s.position_m - tr.position_m
    assert 0.75 < np.sqrt(np.mean(e**2)) / np.sqrt(np.mean(bound**2)) < 1.25

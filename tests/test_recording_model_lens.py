"""The recording-level model with lens distortion: its projection against ``cv2.projectPoints``,
its outline centres against the simulator's distorted rim ellipses, and a recording of the
phone-1080p camera (OpenCV k1 = -0.03, k2 = 0.01) solved with the lens: errors within the
reported sigma, the IMU offsets within 2 sigma; the same data solved as pinhole are refuted."""

import cv2
import jax.numpy as jnp
import numpy as np
import pytest

from occjax.geometry.camera import RadialTangential
from occjax.geometry.recording import solve_recording
from occjax.geometry.rolling_shutter import project_at
from occjax.geometry.rotation import so3_exp
from occjax.geometry.solve import solve_batch

DEG = np.pi / 180
BIAS = np.array([0.7, -0.5, 4.0]) * DEG
NOISE = np.array([0.3, 1.0]) * DEG
PIXEL_SIGMA = 0.05


@pytest.mark.parametrize("dist", [(-0.12, 0.05, 0.002, -0.001, 0.01), (0.08, -0.02, 0.0, 0.003, 0.0)])
def test_projection_equals_opencv(dist):
    rng = np.random.default_rng(0)
    rv, C = np.array([0.1, -0.2, 0.3]), np.array([0.2, 0.1, -0.3])
    R = np.asarray(so3_exp(jnp.asarray(rv)))
    L = np.c_[rng.uniform(-1, 1, (7, 2)), rng.uniform(1.5, 3, 7)]
    uv, _ = project_at(
        jnp.broadcast_to(R, (7, 3, 3)), jnp.broadcast_to(C, (7, 3)), jnp.asarray(L), 900.0,
        jnp.asarray(640.0), jnp.asarray(360.0), distortion=RadialTangential(*dist),
    )  # fmt: skip
    K = np.array([[900.0, 0, 640], [0, 900, 360], [0, 0, 1]])
    ref, _ = cv2.projectPoints(L, rv, -R @ C, K, np.array(dist))
    np.testing.assert_allclose(np.asarray(uv), ref[:, 0], atol=1e-9)


@pytest.fixture(scope="module")
def phone():
    """The phone-1080p camera and trajectory: the simulator's outline centres (distorted rim
    ellipses) plus Gaussian noise, an IMU with a constant offset and white noise."""
    from occjax.sim.simulation import Simulation
    from occjax.testing.sim_truth import outline_observations

    n, N = 30, 8
    sim = Simulation("phone-1080p", n_frames=n, seed=5)
    cam = sim.camera
    assert cam.k1 != 0 and cam.k2 != 0
    obs = outline_observations(sim, n, N)
    uv, world, mask, radius = obs["uv"], obs["world"], obs["mask"], obs["radius"]
    rng = np.random.default_rng(5)
    tr = sim.trajectory
    imu = np.stack([tr.roll, tr.pitch, tr.yaw], -1) + BIAS + rng.normal(0, 1, (n, 3)) * NOISE[[0, 0, 1]]
    uvn = uv + rng.normal(0, PIXEL_SIGMA, uv.shape)
    lens = RadialTangential(*cam.distortion)
    init = solve_batch(uvn, world, mask, focal_px=cam.fx, pixel_sigma=PIXEL_SIGMA, cx=cam.cx, cy=cam.cy, distortion=lens)
    cov = np.broadcast_to(PIXEL_SIGMA**2 * np.eye(2), (n, N, 2, 2))
    common = dict(
        radius_m=radius, R0=np.asarray(so3_exp(jnp.asarray(init.rvec))), C0=np.asarray(init.position_m),
        t_s=sim.t_frames, focal_px=cam.fx, cx=cam.cx, cy=cam.cy, imu=imu, imu_has=np.ones((n, 2), bool),
        motion="static",  # the renderer images each phone-1080p frame at one pose (no motion in the read-out)
    )  # fmt: skip
    return sim, {
        "lens": solve_recording(uvn, cov, world, mask, distortion=cam.distortion, **common),
        "pinhole": solve_recording(uvn, cov, world, mask, **common),
        "data": {"uv": uv, "world": world, "mask": mask, "radius": radius},
    }


def test_the_model_reproduces_the_simulators_distorted_outline_centres(phone):
    """At the true poses the model's LED centres are within 1e-4 px of the simulator's distorted
    rim ellipses (the lens applied to the undistorted outline centre alone is 0.04 px off there)."""
    sim, sols = phone
    d = sols["data"]
    cam, lens = sim.camera, RadialTangential(*sim.camera.distortion)
    worst = []
    for i in range(len(d["uv"])):
        m = d["mask"][i]
        pose = sim.trajectory.pose(i)
        R, C = np.broadcast_to(pose.R_cw, (m.sum(), 3, 3)), np.broadcast_to(pose.C, (m.sum(), 3))
        uv, _ = project_at(
            jnp.asarray(R), jnp.asarray(C), jnp.asarray(d["world"][i, m]), cam.fx, jnp.asarray(cam.cx),
            jnp.asarray(cam.cy), jnp.asarray(d["radius"][i, m]), lens,
        )  # fmt: skip
        worst.append(np.abs(np.asarray(uv) - d["uv"][i, m]).max())
    assert max(worst) < 1e-4


def test_the_outline_centre_through_a_strong_lens_matches_the_simulators_rim_conic():
    """A disc 100 px across seen through k1 = -0.2 (and tangential terms): the second-order
    outline-centre model against the conic fitted to 128 projected rim points."""
    import dataclasses

    from occjax.sim.render import led_truth
    from occjax.sim.simulation import Simulation

    sim = Simulation("phone-1080p", n_frames=2, seed=5)
    cam = dataclasses.replace(sim.camera, k1=-0.2, k2=0.05, p1=0.003, p2=-0.002)
    worst, centre_worst = 0.0, 0.0
    for led in (led for led in sim.scene.leds if led.kind == "occ"):
        pose = sim.trajectory.pose(0)
        t = led_truth(led, cam, pose, sim.t_frame(0), 0)
        args = (
            jnp.asarray(pose.R_cw)[None], jnp.asarray(pose.C)[None], jnp.asarray(led.position_m)[None], cam.fx,
            jnp.asarray(cam.cx), jnp.asarray(cam.cy), jnp.asarray([led.diameter_m / 2]),
        )  # fmt: skip
        uv = np.asarray(project_at(*args, RadialTangential(*cam.distortion))[0])[0]
        worst = max(worst, np.abs(uv - [t["ellipse_u_px"], t["ellipse_v_px"]]).max())
        first = np.asarray(project_at(*args[:6], None, RadialTangential(*cam.distortion))[0])[0]
        centre_worst = max(centre_worst, np.abs(first - [t["ellipse_u_px"], t["ellipse_v_px"]]).max())
    assert worst < 1e-3 and centre_worst > 0.05


def test_a_distorted_recording_is_solved_within_its_sigma(phone):
    sim, sols = phone
    s = sols["lens"]
    assert np.all(s.status == 0)
    z = (s.position_m - sim.trajectory.position_m) / s.sigma_position_m
    assert np.mean(np.abs(z) < 1.96) > 0.87, np.mean(np.abs(z) < 1.96, 0)  # 90 per-axis errors
    assert np.median(np.abs(z)) < 1.0
    assert 0.75 < s.pixel_factor < 1.3
    zb = (s.bias_rad - BIAS) / s.sigma_bias_rad
    assert np.sum(zb**2) < 16.27, zb  # chi-square(3) at 1 - 1e-3: the offsets agree with the simulator's


def test_the_same_data_as_pinhole_are_refuted(phone):
    """Without the lens the LED centres are tenths of a pixel off, several times their 0.05 px:
    the variance factor says so (and locate scales the sigma by it), far outside its standard
    error, and the fixes are worse."""
    sim, sols = phone
    p, s = sols["pinhole"], sols["lens"]
    assert p.pixel_factor > 2.0 and p.pixel_factor > 1.0 + 5 * p.pixel_factor_se
    err = lambda x: np.median(np.linalg.norm(x.position_m - sim.trajectory.position_m, axis=1))
    assert err(p) > 1.5 * err(s)

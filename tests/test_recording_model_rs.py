"""Rolling-shutter observation model and the disc-outline centre, against closed forms, finite
differences and the simulator's truth (its renderer images each LED at the pose of its own time)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from occjax.geometry.rolling_shutter import (
    image_velocity,
    led_times,
    neighbours,
    pose_at,
    project_at,
)
from occjax.geometry.rotation import attitude_to_R_wc, so3_exp


def _pose(rng):
    R = np.asarray(so3_exp(jnp.asarray(rng.normal(0, 0.2, 3)))) @ np.diag([1.0, 1.0, 1.0])
    C = np.array([0.1, -0.2, 1.0]) + rng.normal(0, 0.05, 3)
    return R, C


def test_image_velocity_matches_autodiff_and_finite_differences():
    rng = np.random.default_rng(0)
    R_i, C_i = _pose(rng)
    w, v = np.array([0.3, -0.5, 1.1]), np.array([0.8, -0.4, 0.1])  # rad/s camera axes, m/s
    dt = 0.05  # the neighbour: where the motion takes the camera after dt
    R_n = np.asarray(so3_exp(jnp.asarray(-w * dt))) @ R_i
    C_n = C_i + v * dt
    leds = np.array([[0.5, -0.35, 3.0], [-0.5, 0.35, 3.0], [0.2, 0.1, 3.0]])
    N = len(leds)

    def uv_at(tau):
        t = jnp.full(N, tau)
        R, C = pose_at(R_i, C_i, R_n, C_n, t / dt, t / dt, t, jnp.zeros(3))
        return project_at(R, C, leds, 650.0, 400.0, 300.0)[0]

    closed = image_velocity(jnp.asarray(R_i), jnp.asarray(C_i), leds, 650.0, jnp.asarray(w), jnp.asarray(v))
    auto = jax.jacfwd(uv_at)(0.0)
    h = 1e-6
    fd = (uv_at(h) - uv_at(-h)) / (2 * h)
    np.testing.assert_allclose(np.asarray(auto), np.asarray(closed), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(np.asarray(fd), np.asarray(closed), rtol=1e-6, atol=1e-5)
    assert np.max(np.abs(closed)) > 50  # px/s: the test moves the image


def test_gyro_rotation_equals_interpolation_at_constant_rate():
    rng = np.random.default_rng(1)
    R_i, C_i = _pose(rng)
    w = np.array([0.4, 0.2, -0.9])
    dt, tau = 0.05, np.array([0.0, 0.01, 0.02])
    R_n = np.asarray(so3_exp(jnp.asarray(-w * dt))) @ R_i
    Ra, _ = pose_at(R_i, C_i, R_n, C_i, tau / dt, tau / dt, tau, jnp.zeros(3))
    Rb, _ = pose_at(R_i, C_i, R_n, C_i, tau / dt, 0 * tau, tau, jnp.asarray(w))
    np.testing.assert_allclose(np.asarray(Ra), np.asarray(Rb), atol=1e-12)


def test_led_times_and_neighbours():
    uv = np.array([[[10.0, 100.0], [500.0, 0.0]]])
    np.testing.assert_allclose(led_times(uv, "rows", 40e-6, 1e-4), [[100 * 40e-6 + 5e-5, 5e-5]])
    np.testing.assert_allclose(led_times(uv, "cols", 40e-6, None), [[10 * 40e-6, 500 * 40e-6]])
    with pytest.raises(ValueError, match="readout_axis"):
        led_times(uv, "diagonal", 1e-5, 0)
    t = np.array([0.0, 0.05, 0.10, 0.50, 0.55, 0.60])
    nb, dt = neighbours(t, np.array([True, True, False, True, True, True]), 0.1)
    # frame 1's next is unusable -> previous; frame 3 after a gap -> next; the last -> previous
    np.testing.assert_array_equal(nb, [1, 0, 2, 4, 5, 4])
    np.testing.assert_allclose(dt[[0, 1, 3, 5]], [0.05, -0.05, 0.05, -0.05])
    assert np.isinf(dt[2])


@pytest.fixture(scope="module")
def walk_truth():
    """paper-walk LED truth (no rendering): the renderer's pose at each LED's own time."""
    from occjax.sim.render import led_truth
    from occjax.sim.simulation import Simulation

    sim = Simulation("paper-walk", n_frames=12, seed=4)
    rows = []
    for i in range(11):
        for led in sim.scene.leds:
            t = led_truth(led, sim.camera, sim.pose_arg(i), sim.t_frame(i), i)
            if t["visible"] and not t["cut_by_border"]:
                rows.append((i, led, t))
    return sim, rows


def test_model_reproduces_the_simulators_rolling_shutter_centres(walk_truth):
    """Each LED's centre (its rim ellipse) from the poses at the frame starts, interpolated to the
    LED's own time: within 0.005 px of the simulator's; the frame-as-an-instant model is px off.
    (The simulator times a disc by the line of its centre's image, the model by the measured
    outline centre's line, ~0.1 px away: 4 us, 0.003 px at this motion; with the simulator's time
    the two agree to 1e-9 px.)"""
    sim, rows = walk_truth
    tr, cam = sim.trajectory, sim.camera
    R = lambda k: np.asarray(attitude_to_R_wc(tr.roll[k], tr.pitch[k], tr.yaw[k])).T
    err_rs, err_static = [], []
    for i, led, t in rows:
        uv = np.array([[t["ellipse_u_px"], t["ellipse_v_px"]]])
        tau = led_times(uv, cam.readout_axis, cam.row_time_s, cam.exposure_s)
        s = tau * cam.fps
        radius = np.array([led.diameter_m / 2])
        Rj, Cj = pose_at(R(i), tr.position_m[i], R(i + 1), tr.position_m[i + 1], s, s, tau, jnp.zeros(3))
        err_rs.append(
            np.abs(np.asarray(project_at(Rj, Cj, led.position_m[None], cam.fx, cam.cx, cam.cy, radius)[0]) - uv).max()
        )
        R0, C0 = jnp.asarray(R(i))[None], jnp.asarray(tr.position_m[i])[None]
        err_static.append(
            np.abs(np.asarray(project_at(R0, C0, led.position_m[None], cam.fx, cam.cx, cam.cy, radius)[0]) - uv).max()
        )
    assert len(rows) > 40
    assert max(err_rs) < 5e-3
    assert np.median(err_static) > 0.5


def test_outline_centre_matches_the_rendered_rim_ellipse():
    """Tilted views: the image of the disc centre is 0.1-0.6 px from the rim ellipse's centre; the
    outline-centre model is exact (calibration scenario, 25 deg tilts, 17 cm discs)."""
    from occjax.sim.render import led_truth
    from occjax.sim.simulation import Simulation

    sim = Simulation("calibration", n_frames=90, seed=2)
    cam, tr = sim.camera, sim.trajectory
    d_centre, d_outline = [], []
    for i in range(0, 90, 30):
        R = jnp.asarray(attitude_to_R_wc(tr.roll[i], tr.pitch[i], tr.yaw[i])).T[None]
        C = jnp.asarray(tr.position_m[i])[None]
        for led in sim.scene.leds:
            t = led_truth(led, cam, sim.pose_arg(i), sim.t_frame(i), i)
            if not t["visible"]:
                continue
            ell = np.array([t["ellipse_u_px"], t["ellipse_v_px"]])
            for radius, out in ((None, d_centre), (np.array([led.diameter_m / 2]), d_outline)):
                uv = np.asarray(project_at(R, C, led.position_m[None], cam.fx, cam.cx, cam.cy, radius)[0])[0]
                out.append(np.hypot(*(uv - ell)))
    assert np.median(d_centre) > 0.1 and max(d_outline) < 1e-6

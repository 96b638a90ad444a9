"""The decoder's LED centres have no radial bias against the closed-form image of the disc's rim.

Truth here is independent of the simulator's own truth table: the image of a 3-D circle (centre
X_c, unit plane axes e1, e2, radius r, camera frame) is the conic C = H^-T diag(1, 1, -r^2) H^-1
with the plane's homography H = K [e1 e2 X_c]; its centre is the pole of the line at infinity,
C^-1 (0, 0, 1). Before the local-level correction (occjax.decode.covariance) the decoded centres
sat 0.03-0.06 px towards the principal point on the paper camera (the cos^4 falloff across each
disc moved the half-of-line-maximum edges on the dim side inwards).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from occjax.decode import covariance, decode_frame
from occjax.geometry.rolling_shutter import outline_centre_points
from occjax.sim.optics import led_geometry
from occjax.sim.simulation import Simulation


def rim_ellipse_centre(led, camera, pose) -> np.ndarray:
    """Centre (px) of the image of the LED's rim, from the conic of the projected circle."""
    K = camera.K
    e1, e2 = (pose.R_cw @ e for e in led.basis())
    Xc = pose.R_cw @ led.position_m + pose.tvec
    H = K @ np.stack([e1, e2, Xc], 1)
    Hi = np.linalg.inv(H)
    r = 0.5 * led.diameter_m
    C = Hi.T @ np.diag([1.0, 1.0, -r * r]) @ Hi
    c = np.linalg.solve(C, [0.0, 0.0, 1.0])
    return c[:2] / c[2]


def test_closed_form_rim_centre_is_the_simulator_truth_and_the_model():
    """Truth side: the simulator's rim-ellipse centre (a conic through 128 projected rim points)
    and the solver's outline-centre model (geometry.rolling_shutter) are the closed form, on a
    tilted camera where the ellipse centre is not the image of the LED centre."""
    from occjax.sim.optics import Pose

    sim = Simulation("calibration", n_frames=1, seed=0)
    pose = Pose((0.2, -0.1, 1.0), 0.35, -0.25, 0.3)
    cam = sim.camera
    n_checked = 0
    for led in sim.scene.leds:
        g = led_geometry(led, cam, pose)
        if not g.renderable:
            continue
        c = rim_ellipse_centre(led, cam, pose)
        assert np.allclose(g.ellipse[:2], c, atol=1e-6)
        assert np.hypot(g.u_px - c[0], g.v_px - c[1]) > 0.05  # the perspective offset is real here
        Xc = pose.R_cw @ led.position_m + pose.tvec
        Q = np.asarray(outline_centre_points(Xc[None], pose.R_cw, np.array([0.5 * led.diameter_m]), led.normal))[0]
        q = cam.fx * Q[:2] / Q[2] + np.array([cam.cx, cam.cy])
        assert np.allclose(q, c, atol=1e-6)
        n_checked += 1
    assert n_checked >= 2


def _radial_errors(correct: bool) -> np.ndarray:
    sim = Simulation("paper-table3", n_frames=6, seed=5)
    cam = sim.camera
    pp = np.array([cam.cx, cam.cy])
    out = []
    old = covariance.LOCAL_LEVEL_CORRECTION
    covariance.LOCAL_LEVEL_CORRECTION = correct
    try:
        for i in range(sim.n_frames):
            img, _ = sim.frame(i, with_truth=False)
            pose = sim.trajectory.pose(i)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                leds = decode_frame(img, cam.row_time_s, exposure_s=cam.exposure_s)
            for led in sim.scene.leds:
                g = led_geometry(led, cam, pose)
                if not g.renderable:
                    continue
                c = rim_ellipse_centre(led, cam, pose)
                a = g.ellipse[2]
                if c[0] - a < 2 or c[1] - a < 2 or c[0] + a > cam.width - 3 or c[1] + a > cam.height - 3:
                    continue
                d = [np.subtract(o["center_px"], c) for o in leds]
                if not d:
                    continue
                e = min(d, key=lambda v: float(np.hypot(*v)))
                if np.hypot(*e) < 1.0 and np.hypot(*(c - pp)) > 100:
                    out.append(float(e @ (c - pp) / np.hypot(*(c - pp))))
    finally:
        covariance.LOCAL_LEVEL_CORRECTION = old
    return np.array(out)


@pytest.mark.parametrize("correct", [True, False])
def test_decoded_centres_have_no_radial_bias(correct):
    """Mean radial error (px, negative = towards the principal point) of the decoded centres of
    LEDs 100-500 px off-axis on the paper camera: |mean| < 0.01 px (the decoder's sigma there is
    ~0.02-0.03 px); without the correction it is the old -0.03 px and this check fails."""
    rad = _radial_errors(correct)
    assert rad.size >= 20
    se = rad.std() / np.sqrt(rad.size)
    if correct:
        assert abs(rad.mean()) < 0.01 + 2 * se
    else:  # the test can fail: the uncorrected decoder is biased inwards
        assert rad.mean() < -0.02


def test_distorted_outline_centre_matches_the_rim_conic():
    """Through the phone lens (k1..k3, p1, p2) the centre of the rim's image is D(c0) plus the
    second-order term of the solvers' model (geometry.rolling_shutter.project_at with the disc
    radius; up to 0.5 px here), not D(c0): against the simulator's rim conic on 140 px discs
    1550 px off-axis (a stronger case than the lens tests of the recording model)."""
    import jax.numpy as jnp

    from occjax.geometry.camera import RadialTangential, pinhole, project_camera_points
    from occjax.geometry.rolling_shutter import project_at

    sim = Simulation("phone-photo-2fsook", n_frames=1, seed=1)
    cam = sim.camera
    lens = RadialTangential(*cam.distortion)
    pose = sim.trajectory.pose(0)
    leds = [led for led in sim.scene.leds if led.kind == "occ" and led_geometry(led, cam, pose).renderable]
    assert len(leds) >= 3
    X = np.array([led.position_m for led in leds])
    r = np.array([0.5 * led.diameter_m for led in leds])
    normal = leds[0].normal
    assert all(np.allclose(led.normal, normal) for led in leds)
    n = len(leds)
    R, C = jnp.broadcast_to(pose.R_cw, (n, 3, 3)), jnp.broadcast_to(pose.C, (n, 3))
    args = (jnp.asarray(X), cam.fx, jnp.asarray(cam.cx), jnp.asarray(cam.cy))
    model, _ = project_at(R, C, *args, jnp.asarray(r), lens, normal_w=tuple(normal))
    Xc = X @ pose.R_cw.T + pose.tvec
    Q = outline_centre_points(jnp.asarray(Xc), jnp.asarray(pose.R_cw), jnp.asarray(r), tuple(normal))
    plain = project_camera_points(Q, pinhole(cam.fx, cam.cx, cam.cy, distortion=lens))  # D(c0)
    rim = np.array([led_geometry(led, cam, pose).ellipse[:2] for led in leds])
    assert np.hypot(*(np.asarray(model) - rim).T).max() < 0.02
    assert np.hypot(*(np.asarray(plain) - rim).T).max() > 0.3


def test_the_calibration_bundle_projects_the_distorted_outline_centre():
    """The LED-bundle calibration's residuals at the true pose and intrinsics are the outline
    centres' errors: <= 0.02 px against the simulator's rim conics through the phone lens (before,
    the bundle put the lens on the pinhole outline centre: > 0.3 px off here, see the test above;
    the image of the disc centre, radius left out, is off as well)."""
    import jax.numpy as jnp

    from occjax.calibrate import bundle
    from occjax.geometry.rotation import so3_log

    sim = Simulation("phone-photo-2fsook", n_frames=1, seed=1)
    cam = sim.camera
    assert cam.fx == cam.fy
    pose = sim.trajectory.pose(0)
    leds = [led for led in sim.scene.leds if led.kind == "occ" and led_geometry(led, cam, pose).renderable]
    world = jnp.asarray(np.array([led.position_m for led in leds]))[None]
    rim = jnp.asarray(np.array([led_geometry(led, cam, pose).ellipse[:2] for led in leds]))[None]
    radius = jnp.asarray(np.array([0.5 * led.diameter_m for led in leds]))[None]
    poses = jnp.concatenate([so3_log(jnp.asarray(pose.R_cw)), jnp.asarray(pose.tvec)])[None]
    mask, sigma = jnp.ones(rim.shape[:2], bool), jnp.ones(rim.shape[:2])
    args = (poses, bundle.theta_vector(cam.fx, cam.cx, cam.cy, cam.distortion), world, rim, sigma, mask)
    assert float(jnp.abs(bundle.residuals(*args, radius=radius)).max()) < 0.02
    assert float(jnp.abs(bundle.residuals(*args)).max()) > 0.3  # the disc centre's image

"""LED disc projection against OpenCV, radiometry against the Lambertian line-of-sight model
(paper eq. 27), and the attitude/projection conventions against occjax.geometry."""

import cv2
import numpy as np
import pytest

from occjax import geometry as C
from occjax.sim import LED, CameraModel, Constant, Pose, Scene, render_electrons
from occjax.sim.optics import attitude_R_wc, led_geometry

DEG = np.pi / 180


def major_axis_form(box):
    """cv2 RotatedRect -> (cx, cy, a, b, angle_deg of the major axis mod 180)."""
    (cx, cy), (w, h), ang = box
    if w >= h:
        return cx, cy, w / 2, h / 2, ang % 180
    return cx, cy, h / 2, w / 2, (ang + 90) % 180


def ang_diff(a, b):
    d = (a - b) % 180
    return min(d, 180 - d)


POSES = [
    (Pose((0.1, -0.2, 0.0), 20 * DEG, -15 * DEG, 30 * DEG), (0.3, -0.6, 1.2), (0.0, 0.0), 0.0),
    (Pose((0.0, 0.0, 0.0), -25 * DEG, 10 * DEG, -70 * DEG), (0.35, 0.25, 1.0), (0.0, 0.0), 0.0),
    (Pose((0.2, 0.1, 0.0), 5 * DEG, 25 * DEG, 0.0), (0.5, 0.3, 1.1), (-0.12, 0.03), 0.0),
    (Pose((0.0, 0.0, 0.0), 0.0, 0.0, 0.0), (0.2, 0.1, 1.0), (0.0, 0.0), 30 * DEG),  # tilted LED
]


@pytest.mark.parametrize("pose, led_pos, dist, led_tilt", POSES)
def test_rendered_disc_matches_cv2_projection(pose, led_pos, dist, led_tilt):
    cam = CameraModel(800, 600, 650.0, 655.0, 401.3, 297.8, 1 / 24000, 1 / 8000, 20.0, k1=dist[0], k2=dist[1],
                      psf_sigma_px=0.5)  # fmt: skip
    normal = (np.sin(led_tilt), 0.0, -np.cos(led_tilt))
    led = LED(0, -1, "illumination", led_pos, 0.17, Constant(), 1e7, normal=normal)
    e, geoms = render_electrons(Scene([led], 0.0), cam, pose, 0.0)
    # OpenCV: project the rim and fit an ellipse
    rim = led.rim(720)
    uv, _ = cv2.projectPoints(rim, pose.rvec, pose.tvec, cam.K, cam.dist)
    ref = major_axis_form(cv2.fitEllipse(uv[:, 0].astype(np.float32)))
    # OpenCV on the rendered frame: threshold at half the plateau, contour, fitEllipse
    mask = (e > 0.5 * e.max()).astype(np.uint8)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    got = major_axis_form(cv2.fitEllipse(max(contours, key=len)))
    assert np.hypot(got[0] - ref[0], got[1] - ref[1]) < 0.15, (got, ref)
    # contour points are boundary pixel centres: the fit sits ~half a pixel inside the true edge
    assert -0.9 < got[2] - ref[2] < 0.0 and -0.9 < got[3] - ref[3] < 0.0, (got, ref)
    if ref[2] / ref[3] > 1.05:
        assert ang_diff(got[4], ref[4]) < 1.5
    # moments of the mask: area and centroid of the disc image
    m = cv2.moments(mask, binaryImage=True)
    assert abs(m["m00"] - np.pi * ref[2] * ref[3]) < 0.02 * m["m00"]
    # simulator truth: ellipse and projected centre agree with OpenCV
    g = geoms[0]
    cu, cv_, a, b, ang = g.ellipse
    assert np.hypot(cu - ref[0], cv_ - ref[1]) < 0.02 and abs(a - ref[2]) < 0.02 and abs(b - ref[3]) < 0.02
    if ref[2] / ref[3] > 1.05:
        assert ang_diff(np.degrees(ang), ref[4]) < 0.2
    c_ref, _ = cv2.projectPoints(np.asarray(led_pos, float)[None], pose.rvec, pose.tvec, cam.K, cam.dist)
    np.testing.assert_allclose([g.u_px, g.v_px], c_ref[0, 0], atol=1e-7)


def test_conventions_match_occjax_camera():
    for roll, pitch, yaw in [(0.1, -0.2, 0.3), (-0.4, 0.2, 2.0)]:
        np.testing.assert_allclose(attitude_R_wc(roll, pitch, yaw), C.attitude_to_R_wc(roll, pitch, yaw), atol=1e-12)
        pose = Pose((0.3, -0.1, 1.0), roll, pitch, yaw)
        rvec, tvec = C.pose_from_attitude(np.array(pose.position_m), roll, pitch, yaw)
        led = LED(0, 1, "occ", (0.4, 0.1, 3.0), 0.17, Constant(), 1.0)
        cam = CameraModel(800, 600, 650.0, 650.0, 399.5, 299.5, 4e-5, 1e-4, 20.0, k1=-0.05, k2=0.01)
        g = led_geometry(led, cam, pose)
        uv = C.project(led.position_m[None], rvec, tvec, C.pinhole(650.0, 399.5, 299.5, distortion=C.RadialTangential(-0.05, 0.01)))
        np.testing.assert_allclose([g.u_px, g.v_px], np.asarray(uv)[0], atol=1e-8)


def led_signal(pos, normal=(0.0, 0.0, -1.0), m=1.0, pose=Pose((0.0, 0.0, 0.0))):
    cam = CameraModel(800, 600, 650.0, 650.0, 399.5, 299.5, 1 / 24000, 1 / 8000, 20.0, psf_sigma_px=0.7)
    led = LED(0, -1, "illumination", pos, 0.17, Constant(), 1e7, lambertian_m=m, normal=normal)
    e, _ = render_electrons(Scene([led], 0.0), cam, pose, 0.0)
    return e


def eq27(pos, normal, m, diameter=0.17, n=4000):
    """Paper eq. 27 line-of-sight gain, (m+1)/(2 pi D^2) cos^m(phi) cos(theta), summed over the area
    elements of the disc (camera at the origin looking up the z axis)."""
    normal = np.asarray(normal, float) / np.linalg.norm(normal)
    e1 = np.cross(normal, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(normal, e1)
    k = np.arange(n) + 0.5
    r, a = 0.5 * diameter * np.sqrt(k / n), k * np.pi * (3 - np.sqrt(5))  # equal-area points
    pts = np.asarray(pos, float) + r[:, None] * (np.cos(a)[:, None] * e1 + np.sin(a)[:, None] * e2)
    D = np.linalg.norm(pts, axis=1)
    cos_phi = -(pts @ normal) / D
    cos_theta = pts[:, 2] / D
    return np.mean((m + 1) / (2 * np.pi * D**2) * cos_phi**m * cos_theta)


@pytest.mark.parametrize("m", [1.0, 2.0, 4.5])
def test_total_led_signal_follows_eq27(m):
    cases = [
        ((0.0, 0.0, 1.0), (0.0, 0.0, -1.0)),
        ((0.0, 0.0, 2.0), (0.0, 0.0, -1.0)),
        ((0.0, 0.0, 4.0), (0.0, 0.0, -1.0)),
        ((0.8, 0.0, 2.0), (0.0, 0.0, -1.0)),  # off axis: phi = theta
        ((0.5, -0.4, 1.5), (0.0, 0.0, -1.0)),
        ((0.0, 0.3, 2.0), (0.0, np.sin(0.5), -np.cos(0.5))),  # tilted LED: phi != theta
    ]
    totals = np.array([led_signal(p, n, m).sum() for p, n in cases])
    model = np.array([eq27(p, n, m) for p, n in cases])
    ratio = totals / model
    np.testing.assert_allclose(ratio / ratio[0], 1.0, rtol=0.003)


def test_resolved_pixel_level_does_not_depend_on_distance():
    """Radiance is conserved: the plateau of an on-axis Lambertian disc is the same at 1 m and 3 m,
    while its total signal falls as 1/D^2 (checked above)."""
    near, far = led_signal((0.0, 0.0, 1.0)), led_signal((0.0, 0.0, 3.0))
    np.testing.assert_allclose(near[300, 400], far[300, 400], rtol=1e-3)
    assert near.sum() > 8.5 * far.sum()


@pytest.mark.parametrize("name", ["calibration", "paper-walk"])
def test_off_view_culling_never_drops_a_visible_led(name):
    from occjax.sim import Simulation
    from occjax.sim.optics import may_be_in_view
    from occjax.sim.render import led_truth

    sim = Simulation(name, 120, seed=2)
    culled = 0
    for i in range(0, 120, 3):
        pose = sim.trajectory.pose(i)
        for led in sim.scene.leds:
            if not may_be_in_view(led, sim.camera, pose):
                culled += 1
                assert led_truth(led, sim.camera, pose, 0.0)["visible"] == 0
    assert culled > 0

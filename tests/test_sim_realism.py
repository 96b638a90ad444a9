"""Phone-camera physics of the simulator against independent references: veiling glare (energy,
encircled energy of the tail in closed form, the halo's bands at eq. 20's period), emission
profiles (area mean by quadrature, eq. 27 flux), mirror images (Fermat's principle), rectangular
panels, the radial-tangential lens model (cv2.projectPoints) and the sRGB tone curve."""

import dataclasses

import cv2
import numpy as np
import pytest
from scipy import integrate, optimize

from occjax.sim import LED, CameraModel, Constant, Pose, Scene, SensorModel, render_electrons
from occjax.sim.emission import EmissionProfile
from occjax.sim.optics import Mirror, led_geometry, mirror_led, project_points
from occjax.sim.psf import GlarePSF
from occjax.sim.render import led_truth
from occjax.sim.waveform import Clock, Tone

CAM = CameraModel(1200, 1000, 650.0, 650.0, 599.5, 499.5, 1 / 48000, 1 / 8000, 20.0, psf_sigma_px=0.7)
LOOK_UP = Pose((0.0, 0.0, 0.0))


def electrons(leds, cam=CAM, pose=LOOK_UP, t=0.0):
    return render_electrons(Scene(list(leds), 0.0), cam, pose, t)[0]


def disc(pos=(0.05, -0.03, 2.0), diameter=0.17, wf=None, **kw):
    return LED(0, -1, "illumination", pos, diameter, wf or Constant(), 1e7, **kw)


GLARE = GlarePSF(fraction=0.05, r0_px=8.0, power=3.5, radius_px=300)


def test_glare_conserves_energy_and_only_moves_light_outwards():
    plain = electrons([disc()])
    glared = electrons([disc()], dataclasses.replace(CAM, glare=GLARE))
    np.testing.assert_allclose(glared.sum(), plain.sum(), rtol=1e-10)
    assert glared.max() < plain.max() and glared.max() > (1 - GLARE.fraction) * plain.max() * 0.99
    assert (plain[:, :400] == 0).all() and glared[:, :400].sum() > 0  # light reaches far from the disc


def test_glare_tail_has_the_closed_form_encircled_energy():
    """A point-like LED: the share of its light beyond radius r is fraction * (1 - EE(r)) with the
    tail's continuous encircled energy (Moffat integral), for r well outside the core."""
    g = GlarePSF(fraction=0.05, r0_px=10.0, power=3.0, radius_px=400)
    cam = dataclasses.replace(CAM, glare=g)
    led = disc(pos=(0.0, 0.0, 20.0), diameter=0.05)  # 1.6 px across
    e = electrons([led], cam)
    geom = led_geometry(led, cam, LOOK_UP)
    v, u = np.mgrid[: cam.height, : cam.width]
    r = np.hypot(u - geom.u_px, v - geom.v_px)
    for radius in (20.0, 60.0, 150.0, 350.0):
        outside = e[r > radius].sum() / e.sum()
        assert outside == pytest.approx(g.fraction * (1 - g.encircled_energy(radius)), rel=0.03, abs=2e-5)


def test_halo_carries_the_bands_at_the_eq20_period():
    """Rows of the halo above and below a tone LED's disc are banded like the disc: their profile,
    normalised by the same LED unmodulated, repeats every 1 / (f t_r) lines (eq. 20: bands
    w = 1 / (2 f t_r) wide) and swings as deep as the disc's."""
    f = 3000.0 * (1 + 0.0004)  # as the camera sees it
    cam = dataclasses.replace(CAM, glare=GLARE)
    tone = Tone(3000.0, Clock(offset=0.0004, t0_s=-1.3e-4), phase_cycles=0.2)
    mod = electrons([disc(wf=tone)], cam)
    flat = electrons([disc()], cam)
    geom = led_geometry(disc(), cam, LOOK_UP)
    u = int(round(geom.u_px))
    v_edge = int(np.ceil(geom.bbox[3])) + 6
    rows = np.arange(v_edge, v_edge + 160)  # halo only, below the disc
    m = mod[rows, u] / flat[rows, u]
    period_true = 1.0 / (f * cam.row_time_s)

    def model(n, p, a, phi, c):
        return c + a * np.cos(2 * np.pi * n / p + phi)

    spec = np.abs(np.fft.rfft(m - m.mean(), 4096))
    p0 = 4096 / (np.argmax(spec[5:]) + 5)
    (p, a, _, _), _ = optimize.curve_fit(model, rows.astype(float), m, p0=[p0, 0.3, 0.0, 0.5])
    assert p == pytest.approx(period_true, rel=2e-3)
    # the halo is gated exactly like the disc: its modulation equals the on-time of each row
    on = tone.exposure_on_time(rows * cam.row_time_s, cam.exposure_s) / cam.exposure_s
    np.testing.assert_allclose(m, on, atol=1e-9)


@pytest.mark.parametrize(
    "profile",
    [
        EmissionProfile("dome", depth=0.3),
        EmissionProfile("dome", depth=1.0),
        EmissionProfile("hotspot", spot_gain=2.0, spot_sigma=0.25),
    ],
)
def test_emission_profile_keeps_the_flux_and_shapes_the_disc(profile):
    mean, _ = integrate.quad(lambda rho: profile.radiance(rho * rho) * 2 * rho, 0.0, 1.0)
    assert mean == pytest.approx(1.0, abs=1e-10)
    uniform = electrons([disc()])
    shaped = electrons([disc(profile=profile)])
    np.testing.assert_allclose(shaped.sum(), uniform.sum(), rtol=2e-3)  # same eq. 27 signal
    geom = led_geometry(disc(), CAM, LOOK_UP)
    a = geom.ellipse[2]  # semi-axis in px (the LED is nearly fronto-parallel)
    cu, cv = int(round(geom.u_px)), int(round(geom.v_px))
    rho2 = lambda u, v: ((u - geom.u_px) ** 2 + (v - geom.v_px) ** 2) / a**2
    for rho in (0.3, 0.6):
        u = cu + int(round(rho * a))
        got = shaped[cv, u] / shaped[cv, cu]
        want = profile.radiance(rho2(u, cv)) / profile.radiance(rho2(cu, cv))
        assert got == pytest.approx(want, rel=0.01)


def fermat_point(C, P, q, n, e1, e2):
    """The specular point on the plane (q, n): where the light path C -> X -> P is shortest."""

    def length(ab):
        X = q + ab[0] * e1 + ab[1] * e2
        return np.linalg.norm(X - C) + np.linalg.norm(X - P)

    ab = optimize.minimize(length, [0.0, 0.0], method="Nelder-Mead", options={"xatol": 1e-11, "fatol": 1e-14}).x
    return q + ab[0] * e1 + ab[1] * e2, length(ab)


def test_mirror_image_is_where_fermat_puts_the_reflection():
    """A 4 % glossy wall beside a ceiling LED: the rendered reflection's centre is the projection of
    the specular point (found by minimising the path length, not by the mirror formula), its flux is
    the reflectance times eq. 27 for the unfolded path, and it is absent from behind the wall."""
    src = LED(0, 7, "tone", (0.3, 0.2, 2.0), 0.17, Constant(), 1e7)
    wall = Mirror((0.0, 0.9, 1.0), (0.0, -1.0, 0.0), reflectance=0.04)
    virt = mirror_led(src, 1, wall)
    assert virt.kind == "reflection" and virt.reflection_of == 0 and virt.led_id == 7
    pose = Pose((0.0, 0.0, 0.0), roll=-0.35)  # looks towards +y and the wall
    C = pose.C
    X, L = fermat_point(C, src.position_m, wall._q, wall._n, *wall.basis())
    # the virtual LED lies on the sight line through the specular point, at the path's length
    np.testing.assert_allclose(virt.position_m, C + L * (X - C) / np.linalg.norm(X - C), atol=1e-6)
    uv_spec, _ = project_points(X[None], CAM, pose)
    e = electrons([virt], pose=pose)
    v, u = np.mgrid[: CAM.height, : CAM.width]
    centroid = np.array([(e * u).sum(), (e * v).sum()]) / e.sum()
    np.testing.assert_allclose(centroid, uv_spec[0], atol=0.5)  # + the perspective bias of a tilted disc
    direct = electrons([LED(0, 7, "tone", virt.position_m, 0.17, Constant(), 1e7, normal=virt.normal)], pose=pose)
    assert e.sum() == pytest.approx(0.04 * direct.sum(), rel=1e-9)
    behind = Pose((0.0, 1.2, 0.0), roll=-0.35)
    assert not led_geometry(virt, CAM, behind).renderable
    assert led_truth(virt, CAM, behind, 0.0)["visible"] == 0


def test_finite_mirror_shows_only_what_its_extent_reflects():
    src = LED(0, 7, "tone", (0.3, 0.2, 2.0), 0.17, Constant(), 1e7)
    pose = Pose((0.0, 0.0, 0.0), roll=-0.35)
    full = mirror_led(src, 1, Mirror((0.0, 0.9, 1.0), (0.0, -1.0, 0.0), 0.04))
    e_full = electrons([full], pose=pose)
    X, _ = fermat_point(pose.C, src.position_m, full.mirror._q, full.mirror._n, *full.mirror.basis())
    # a mirror whose edge passes through the specular point: about half of the reflection remains
    m = full.mirror
    e1, e2 = m.basis()
    a = (X - m._q) @ e1
    half = mirror_led(src, 1, Mirror(tuple(m._q + (a + 1.0) * e1), (0.0, -1.0, 0.0), 0.04, size_m=(2.0, 5.0)))
    share = electrons([half], pose=pose).sum() / e_full.sum()
    assert 0.35 < share < 0.65
    frac = led_truth(half, CAM, pose, 0.0)["visible_fraction"]
    assert frac == pytest.approx(share, abs=0.08)


def test_rectangular_panel_covers_its_projected_area():
    D, w, h = 3.0, 0.6, 1.0
    panel = LED(0, -1, "illumination", (0.0, 0.0, D), 1.0, Constant(), 1e7, rect_m=(w, h), rect_up=(0.0, 1.0, 0.0))
    e = electrons([panel])
    lit = (e > 0.5 * e.max()).sum()
    assert lit == pytest.approx((w * CAM.fx / D) * (h * CAM.fy / D), rel=0.01)
    ys, xs = np.nonzero(e > 0.5 * e.max())
    assert np.ptp(ys) > np.ptp(xs)  # the 1 m side runs along world y = image v


def test_radial_tangential_distortion_matches_cv2():
    dist = (0.08, -0.2, 0.0008, -0.0005, 0.1)
    cam = dataclasses.replace(CAM, k1=dist[0], k2=dist[1], p1=dist[2], p2=dist[3], k3=dist[4])
    pose = Pose((0.1, -0.2, 0.0), 0.3, -0.25, 0.5)
    rng = np.random.default_rng(1)
    pts = np.c_[rng.uniform(-1.2, 1.2, (200, 2)), rng.uniform(1.5, 3.0, 200)]
    uv, _ = project_points(pts, cam, pose)
    ref, _ = cv2.projectPoints(pts, pose.rvec, pose.tvec, cam.K, np.array(dist))
    np.testing.assert_allclose(uv, ref[:, 0], atol=1e-9)
    # the rendered disc lands where OpenCV projects its rim
    led = disc(pos=(0.5, -0.1, 2.0))
    e = electrons([led], cam, pose)
    assert led_truth(led, cam, pose, 0.0)["visible_fraction"] == 1.0
    mask = (e > 0.5 * e.max()).astype(np.uint8)
    m = cv2.moments(mask, binaryImage=True)
    rim, _ = cv2.projectPoints(led.rim(720), pose.rvec, pose.tvec, cam.K, np.array(dist))
    (cx, cy), _, _ = cv2.fitEllipse(rim[:, 0].astype(np.float32))
    np.testing.assert_allclose([m["m10"] / m["m00"], m["m01"] / m["m00"]], [cx, cy], atol=0.15)


def test_srgb_tone_curve_and_its_code_law():
    s = SensorModel(tone_curve="srgb", gain_dn_per_e=0.04, read_noise_e=0.6, black_level_dn=0.08, black_point_e=0.8)
    x = np.array([0.0, 0.5, 0.79, 10.0, 50.0, 255.0])
    y = x / 255
    ref = np.where(y <= 0.0031308, 12.92 * y, 1.055 * y ** (1 / 2.4) - 0.055) * 255  # IEC 61966-2-1
    np.testing.assert_allclose(s._tone(x), ref, rtol=1e-12)
    np.testing.assert_allclose(s._tone_inverse(s._tone(x)), x, atol=1e-9)
    # the exact code law of a pixel against direct simulation of the same chain
    rng = np.random.default_rng(3)
    lam, n = 30.0, 400_000
    e = rng.poisson(lam + s.dark_current_e_per_s * 1e-4, n) + rng.normal(0, s.read_noise_e, n)
    codes = np.rint(s._tone(np.maximum(e - s.black_point_e, 0) * s.gain_dn_per_e + s.black_level_dn)).astype(int)
    hist = np.bincount(codes, minlength=256) / n
    p = s.dn_distribution(lam, 1e-4)
    assert np.abs(hist - p).max() < 3e-3
    np.testing.assert_allclose((np.arange(256) * p).sum(), codes.mean(), atol=0.01)

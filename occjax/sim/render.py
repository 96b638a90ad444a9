"""Frame rendering: the rolling-shutter image of a scene of LEDs, and its per-LED truth.

Image formation (per frame, camera pose fixed during the frame):

    electrons(u, v) = ambient * exposure
                    + sum_LED radiance_LED * [PSF * coverage_LED](u, v) * on_time_LED(line)

where ``coverage_LED`` is the supersampled radiometric coverage of the disc (see
:mod:`occjax.sim.optics`) and ``on_time_LED(line)`` the exact on-time of the LED's waveform within
the line's exposure window ``[t_frame + line * row_time, + exposure]`` (line = row, or column when
``readout_axis == "cols"``). The PSF blurs the LED's instantaneous image, so it acts on coverage
before the temporal gating of each line: a stripe's edge stays as sharp as the exposure allows.
The sensor (:mod:`occjax.sim.sensor`) then adds shot and read noise, gain, saturation, 8 bits.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from occjax.sim.optics import LED, CameraModel, Pose, led_geometry, may_be_in_view, render_led_patch
from occjax.sim.sensor import SensorModel


@dataclasses.dataclass
class Scene:
    """LEDs (OCC, tone and illumination) and uniform ambient light (electrons per second per pixel)."""

    leds: list
    ambient_e_per_s: float = 0.0


TRUTH_LED_COLUMNS = (
    "frame", "t_frame_s", "led_index", "led_id", "kind", "u_px", "v_px", "ellipse_u_px", "ellipse_v_px",
    "semi_major_px", "semi_minor_px", "angle_rad", "bbox_u0", "bbox_v0", "bbox_u1", "bbox_v1", "in_front",
    "visible", "cut_by_border", "visible_fraction", "distance_m", "irradiance_angle_rad", "incidence_angle_rad",
    "on_level_e", "line_first", "line_last", "symbol_index_first", "symbol_index_last", "symbol", "symbol_first",
    "symbol_last", "packet_pos", "boundary_in_image", "boundary_line", "freq_hz", "freq_first_hz", "freq_last_hz",
    "t_led_s",
)  # fmt: skip


def _sunflower(n: int = 256) -> np.ndarray:
    """(n, 2) points evenly covering the unit disc (equal-area)."""
    k = np.arange(n) + 0.5
    r = np.sqrt(k / n)
    a = k * math.pi * (3 - math.sqrt(5))
    return np.stack([r * np.cos(a), r * np.sin(a)], -1)


_DISC = _sunflower()


def led_pose(led: LED, camera: CameraModel, pose, t_frame: float):
    """(pose for this LED's image, t_led): t_led is the camera time of the LED's mid-readout (the
    line through its projected centre, clamped to the sensor, plus half the exposure).

    pose: a :class:`Pose` (camera still during the frame) or a callable ``t -> Pose`` (camera moving
    during readout: the LED is imaged at the pose of its own mid-readout time)."""
    from occjax.sim.optics import project_points

    moving = not isinstance(pose, Pose)
    p = pose(t_frame) if moving else pose
    t_led = float("nan")
    for _ in range(20 if moving else 1):  # fixed point t = t(line(pose(t))); contracts fast
        uv, z = project_points(led.position_m[None], camera, p)
        if not z[0] > 0:
            return p, t_frame
        line = uv[0, 1] if camera.readout_axis == "rows" else uv[0, 0]
        line = min(max(float(line), 0.0), camera.n_lines - 1.0)
        t_new = t_frame + line * camera.row_time_s + 0.5 * camera.exposure_s
        done = abs(t_new - t_led) < 1e-9
        t_led = t_new
        if moving:
            p = pose(t_led)
        if done:
            break
    return p, t_led


def led_truth(led: LED, camera: CameraModel, pose, t_frame: float, frame: int = 0, geom=None) -> dict:
    """Truth of one LED in one frame (one row of truth_leds.csv); see docs/simulator.md.

    pose: a :class:`Pose` or a callable ``t -> Pose`` (see :func:`led_pose`)."""
    from occjax.sim.optics import project_points

    pose, t_led = led_pose(led, camera, pose, t_frame)
    g = led_geometry(led, camera, pose) if geom is None else geom
    W, H = camera.width, camera.height
    row = {c: float("nan") for c in TRUTH_LED_COLUMNS}
    row.update(frame=int(frame), t_frame_s=float(t_frame), led_index=led.index, led_id=led.led_id, kind=led.kind)
    row.update(in_front=int(g.in_front), distance_m=g.distance_m, t_led_s=t_led)
    row["irradiance_angle_rad"] = math.acos(max(-1.0, min(1.0, g.cos_phi)))
    row["incidence_angle_rad"] = math.acos(max(-1.0, min(1.0, g.cos_theta)))
    visible = False
    if g.in_front:
        row.update(u_px=g.u_px, v_px=g.v_px)
        row.update(
            zip(("ellipse_u_px", "ellipse_v_px", "semi_major_px", "semi_minor_px", "angle_rad"), g.ellipse, strict=True)
        )
        row.update(zip(("bbox_u0", "bbox_v0", "bbox_u1", "bbox_v1"), g.bbox, strict=True))
        pts = led.area_points(_DISC)
        uv, _ = project_points(pts, camera, pose)
        inside = (uv[:, 0] >= -0.5) & (uv[:, 0] <= W - 0.5) & (uv[:, 1] >= -0.5) & (uv[:, 1] <= H - 0.5)
        if led.mirror is not None:
            inside &= led.mirror.passes(pose.C, pts)
        frac = float(inside.mean()) if g.facing else 0.0
        u0, v0, u1, v1 = g.bbox
        visible = g.facing and frac > 0
        row["visible_fraction"] = frac
        row["cut_by_border"] = int(visible and (u0 < -0.5 or v0 < -0.5 or u1 > W - 0.5 or v1 > H - 0.5))
        w = g.cos_theta**4 * max(g.cos_phi, 0.0) ** (led.lambertian_m - 1.0)
        row["on_level_e"] = led.radiance_e_per_s * w * camera.exposure_s
        if led.profile is not None:
            row["on_level_e"] *= float(led.profile.radiance(0.0))
    row["visible"] = int(visible)
    if not g.in_front:
        row["cut_by_border"] = 0
        row["visible_fraction"] = 0.0
    wf = led.waveform
    if visible:
        lo, hi = (g.bbox[1], g.bbox[3]) if camera.readout_axis == "rows" else (g.bbox[0], g.bbox[2])
        n_lines = camera.n_lines
        lf = int(max(0, math.ceil(lo - 0.5)))
        ll = int(min(n_lines - 1, math.floor(hi + 0.5)))
        row.update(line_first=lf, line_last=ll)
        ta = t_frame + lf * camera.row_time_s
        tb = t_frame + ll * camera.row_time_s + camera.exposure_s
        ka, kb = int(wf.symbol_index(ta)), int(wf.symbol_index(np.nextafter(tb, -np.inf)))
        row.update(symbol_index_first=ka, symbol_index_last=kb)
        row.update(symbol_first=int(wf.symbol_value(ka)), symbol_last=int(wf.symbol_value(kb)))
        row.update(freq_first_hz=float(wf.frequency_of_index(ka)), freq_last_hz=float(wf.frequency_of_index(kb)))
        # majority symbol: the one overlapping [ta, tb] the longest
        ks = np.arange(ka, kb + 1)
        if hasattr(wf, "rate"):  # symbols at a symbol rate (2FSOOK and other binary schemes)
            bounds = wf.clock.camera_time(np.arange(ka, kb + 2) / wf.rate)
            overlap = np.minimum(bounds[1:], tb) - np.maximum(bounds[:-1], ta)
            km = int(ks[np.argmax(overlap)])
            row["boundary_in_image"] = int(kb > ka)
            row["boundary_line"] = float((bounds[1] - t_frame) / camera.row_time_s) if kb > ka else float("nan")
        else:
            km = ka
            row["boundary_in_image"] = 0
        row.update(symbol=int(wf.symbol_value(km)), packet_pos=int(wf.packet_position(km)))
        row["freq_hz"] = float(wf.frequency_of_index(km))
    return row


def render_electrons(scene: Scene, camera: CameraModel, pose, t_frame: float, supersample: int = 4, sensor=None):
    """Noise-free mean electrons per pixel, (H, W) float64, and the per-LED geometries (None for an
    LED that is certainly outside the image). pose: a :class:`Pose` or ``t -> Pose`` (:func:`led_pose`).
    sensor: a colour :class:`SensorModel` (``cfa`` set) makes this the raw mosaic: each photosite
    collects its own channel's share of every source (``sensor.cfa_response(led.rgb)``)."""
    img = np.full((camera.height, camera.width), scene.ambient_e_per_s * camera.exposure_s, dtype=np.float64)
    cfa = sensor.cfa_index(camera.height, camera.width) if sensor is not None and sensor.cfa else None
    if cfa is not None:
        img *= sensor.cfa_response()[cfa]
    geoms = []
    moving = not isinstance(pose, Pose)
    pose_fn = pose
    for led in scene.leds:
        if moving:
            pose = led_pose(led, camera, pose_fn, t_frame)[0]
        if not may_be_in_view(led, camera, pose):
            geoms.append(None)  # certainly off the image: no light reaches the sensor
            continue
        g = led_geometry(led, camera, pose)
        geoms.append(g)
        out = render_led_patch(led, camera, pose, g, supersample)
        if out is None:
            continue
        patch, u0, v0 = out
        h, w = patch.shape
        if camera.readout_axis == "rows":
            t = t_frame + (v0 + np.arange(h)) * camera.row_time_s
            on = led.waveform.exposure_on_time(t, camera.exposure_s)[:, None]
        else:
            t = t_frame + (u0 + np.arange(w)) * camera.row_time_s
            on = led.waveform.exposure_on_time(t, camera.exposure_s)[None, :]
        if cfa is None:
            img[v0 : v0 + h, u0 : u0 + w] += led.radiance_e_per_s * patch * on
        else:
            colour = sensor.cfa_response(led.rgb)[cfa[v0 : v0 + h, u0 : u0 + w]]
            img[v0 : v0 + h, u0 : u0 + w] += led.radiance_e_per_s * patch * on * colour
    return img, geoms


def render_frame(
    scene: Scene,
    camera: CameraModel,
    pose,
    t_frame: float,
    rng: np.random.Generator | None = None,
    sensor: SensorModel = SensorModel(),
    noise: bool = True,
    frame: int = 0,
    supersample: int = 4,
):
    """Render one frame: (uint8 image (H, W), or (H, W, 3) BGR for a colour sensor; list of per-LED
    truth dicts (led_truth rows)).

    pose: a :class:`Pose`, or a callable ``t -> Pose`` for a camera moving during readout.
    t_frame: camera time (s) at which line 0 starts exposing. rng: needed when noise is True.
    """
    if noise and rng is None:
        raise ValueError("render_frame: pass an rng (or noise=False)")
    e, geoms = render_electrons(scene, camera, pose, t_frame, supersample, sensor)
    img = sensor.digitise(
        e, camera.exposure_s, rng, noise=noise, background_e=scene.ambient_e_per_s * camera.exposure_s
    )
    truth = [led_truth(led, camera, pose, t_frame, frame, g) for led, g in zip(scene.leds, geoms, strict=True)]
    # (led_truth re-derives each LED's pose exactly as render_electrons did)
    return img, truth

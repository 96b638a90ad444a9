"""Camera geometry and the exact rendering of an LED disc's image (numpy, float64).

Conventions are those of :mod:`occjax.geometry` (OpenCV): ``X_c = R_cw X_w + t``; pixel centres at
integer coordinates; attitude ``R_wc = Rz(yaw) Ry(pitch) Rx(roll)`` (camera looks up at zero).

The disc is rendered by back-projection: every (sub)pixel ray is undistorted, cast from the camera
centre and intersected with the LED plane; it is lit when the hit lies within the disc radius. A
tilted camera therefore sees the exact perspective ellipse (and its distorted version).

Radiometry. A generalised Lambertian LED of order ``m`` has radiant intensity
``I(phi) = I0 cos^m(phi)`` and radiance ``L(phi) ~ cos^(m-1)(phi)``; a pixel that sees the LED at
angle ``theta`` off the optical axis collects ``L cos^4(theta)`` (aperture foreshortening and the
pinhole's pixel solid angle ``cos^3(theta) / (fx fy)``). Summed over the LED image this is exactly
the paper's eq. (27) line-of-sight gain ``H ~ (m+1)/(2 pi D^2) cos^m(phi) cos(theta)``: the total
signal of an LED falls as 1/D^2 while the level of a resolved pixel does not depend on distance.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import cv2
import numpy as np


def _rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def attitude_R_wc(roll: float, pitch: float, yaw: float = 0.0) -> np.ndarray:
    """Camera-to-world rotation Rz(yaw) Ry(pitch) Rx(roll), as :func:`occjax.geometry.attitude_to_R_wc`."""
    return _rz(yaw) @ _ry(pitch) @ _rx(roll)


@dataclasses.dataclass(frozen=True)
class CameraModel:
    """Intrinsics, rolling shutter and lens of a camera.

    width, height: pixels. fx, fy, cx, cy: pixels. k1, k2, p1, p2, k3: OpenCV radial-tangential
    distortion (``cv2.projectPoints`` order k1, k2, p1, p2, k3).
    row_time_s: rolling-shutter line time (s); line n starts exposing at t_frame + n * row_time_s,
    where a line is a row (``readout_axis="rows"``) or a column (``"cols"``).
    exposure_s: exposure of every line (s). fps: frame rate. psf_sigma_px: Gaussian core of the
    lens PSF (px). glare: optional long-tailed veiling-glare part of the PSF
    (:class:`occjax.sim.psf.GlarePSF`); None = the Gaussian core only.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    row_time_s: float
    exposure_s: float
    fps: float
    k1: float = 0.0
    k2: float = 0.0
    readout_axis: str = "rows"
    psf_sigma_px: float = 0.7
    p1: float = 0.0
    p2: float = 0.0
    k3: float = 0.0
    glare: object = None  # occjax.sim.psf.GlarePSF or None

    def __post_init__(self):
        if self.readout_axis not in ("rows", "cols"):
            raise ValueError(f"readout_axis must be 'rows' or 'cols', got {self.readout_axis!r}")
        if not (self.width > 0 and self.height > 0 and self.fx > 0 and self.fy > 0):
            raise ValueError("camera width, height, fx, fy must be positive")
        if not (self.row_time_s > 0 and self.exposure_s > 0 and self.fps > 0):
            raise ValueError("row_time_s, exposure_s and fps must be positive")
        if self.n_lines * self.row_time_s > 1.0 / self.fps + 1e-12:
            raise ValueError(
                f"readout of {self.n_lines} lines x {self.row_time_s} s exceeds the frame period 1/{self.fps} s"
            )

    @property
    def n_lines(self) -> int:
        return self.height if self.readout_axis == "rows" else self.width

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def dist(self) -> np.ndarray:
        """OpenCV distortion vector (k1, k2, p1, p2, k3)."""
        return np.array([self.k1, self.k2, self.p1, self.p2, self.k3])

    @property
    def distortion(self) -> tuple:
        return (self.k1, self.k2, self.p1, self.p2, self.k3)

    def meta(self) -> dict:
        """meta.json camera block (p1, p2, k3 only when non-zero: the reader defaults them to 0)."""
        extra = {k: float(getattr(self, k)) for k in ("p1", "p2", "k3") if getattr(self, k) != 0.0}
        return {
            "width": int(self.width),
            "height": int(self.height),
            "fx": float(self.fx),
            "fy": float(self.fy),
            "cx": float(self.cx),
            "cy": float(self.cy),
            "k1": float(self.k1),
            "k2": float(self.k2),
            **extra,
        }


@dataclasses.dataclass(frozen=True)
class Pose:
    """Camera centre (world, m) and attitude (rad)."""

    position_m: tuple
    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0

    def __post_init__(self):
        R_wc = attitude_R_wc(self.roll, self.pitch, self.yaw)
        C = np.asarray(self.position_m, dtype=np.float64)
        object.__setattr__(self, "_R_wc", R_wc)
        object.__setattr__(self, "_C", C)
        object.__setattr__(self, "_t", -R_wc.T @ C)

    @property
    def R_wc(self) -> np.ndarray:
        return self._R_wc

    @property
    def R_cw(self) -> np.ndarray:
        return self._R_wc.T

    @property
    def C(self) -> np.ndarray:
        return self._C

    @property
    def tvec(self) -> np.ndarray:
        return self._t

    @property
    def rvec(self) -> np.ndarray:
        return cv2.Rodrigues(self.R_cw)[0][:, 0]


def _radial(r2, k1, k2, k3):
    """Radial factor 1 + k1 r^2 + k2 r^4 + k3 r^6 (k3 term only when non-zero: same floats as before)."""
    radial = 1.0 + k1 * r2 + k2 * r2 * r2
    return radial + k3 * r2 * r2 * r2 if k3 != 0.0 else radial


def distort(xn, k1: float, k2: float, p1: float = 0.0, p2: float = 0.0, k3: float = 0.0):
    """Normalised undistorted (..., 2) -> distorted (..., 2): OpenCV's radial-tangential model
    ``x' = x (1 + k1 r^2 + k2 r^4 + k3 r^6) + 2 p1 x y + p2 (r^2 + 2 x^2)`` and
    ``y' = y (1 + ...) + p1 (r^2 + 2 y^2) + 2 p2 x y`` (as cv2.projectPoints)."""
    x, y = xn[..., 0], xn[..., 1]
    r2 = x * x + y * y
    radial = _radial(r2, k1, k2, k3)
    if p1 == 0.0 and p2 == 0.0:
        return xn * radial[..., None]
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return np.stack([xd, yd], -1)


def undistort(xd, k1: float, k2: float, p1: float = 0.0, p2: float = 0.0, k3: float = 0.0, iters: int = 50,
              tol: float = 1e-13):  # fmt: skip
    """Inverse of :func:`distort` by fixed-point iteration (as cv2.undistortPoints:
    ``x = (x' - tangential(x)) / radial(x)``), until the largest update is below ``tol``
    (normalised units)."""
    if k1 == 0.0 and k2 == 0.0 and p1 == 0.0 and p2 == 0.0 and k3 == 0.0:
        return xd
    xd0, yd0 = xd[..., 0], xd[..., 1]
    x, y = xd0.copy(), yd0.copy()
    tangential = p1 != 0.0 or p2 != 0.0
    for _ in range(iters):
        r2 = x * x + y * y
        s = 1.0 / _radial(r2, k1, k2, k3)
        if tangential:
            xn = (xd0 - 2.0 * p1 * x * y - p2 * (r2 + 2.0 * x * x)) * s
            yn = (yd0 - p1 * (r2 + 2.0 * y * y) - 2.0 * p2 * x * y) * s
        else:
            xn, yn = xd0 * s, yd0 * s
        step = max(float(np.abs(xn - x).max(initial=0.0)), float(np.abs(yn - y).max(initial=0.0)))
        x, y = xn, yn
        if step < tol:
            break
    return np.stack([x, y], -1)


@functools.lru_cache(maxsize=32)
def view_bounds(camera: CameraModel):
    """(xmin, xmax, ymin, ymax): normalised (undistorted) extent of the image border."""
    n = 256
    u = np.concatenate(
        [np.linspace(-0.5, camera.width - 0.5, n)] * 2 + [np.full(n, -0.5), np.full(n, camera.width - 0.5)]
    )
    v = np.concatenate(
        [np.full(n, -0.5), np.full(n, camera.height - 0.5)] + [np.linspace(-0.5, camera.height - 0.5, n)] * 2
    )
    xd = np.stack([(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy], -1)
    xn = undistort(xd, *camera.distortion)
    return float(xn[:, 0].min()), float(xn[:, 0].max()), float(xn[:, 1].min()), float(xn[:, 1].max())


def may_be_in_view(led: LED, camera: CameraModel, pose: Pose, margin: float = 3.0) -> bool:
    """Cheap conservative test: False only when the LED is certainly outside the image."""
    Xc = pose.R_cw @ led.position_m + pose.tvec
    r = 0.5 * led.diameter_m
    if Xc[2] <= r:
        return True  # near or behind the camera plane: let the exact test decide
    x, y = Xc[0] / Xc[2], Xc[1] / Xc[2]
    ang = margin * r / (Xc[2] - r) + 0.02
    if camera.glare is not None:  # its halo reaches radius_px beyond the disc
        ang += camera.glare.radius_px / min(camera.fx, camera.fy)
    x0, x1, y0, y1 = view_bounds(camera)
    return x0 - ang <= x <= x1 + ang and y0 - ang <= y <= y1 + ang


def project_points(points_w, camera: CameraModel, pose: Pose):
    """World points (N, 3) -> pixels (N, 2) and camera depth z (N,). Matches cv2.projectPoints."""
    Xc = np.asarray(points_w, dtype=np.float64) @ pose.R_cw.T + pose.tvec
    z = Xc[:, 2]
    xn = Xc[:, :2] / np.where(np.abs(z) > 1e-12, z, 1e-12)[:, None]
    xd = distort(xn, *camera.distortion)
    uv = np.stack([camera.fx * xd[:, 0] + camera.cx, camera.fy * xd[:, 1] + camera.cy], -1)
    return uv, z


def plane_basis(normal, up=None):
    """(e1, e2): unit vectors spanning the plane with this unit normal, e2 along ``up`` (default
    world +z; +y when ``up`` is nearly the normal) projected into the plane, e1 = e2 x normal."""
    n = np.asarray(normal, dtype=np.float64)
    up = np.asarray(up if up is not None else (0.0, 0.0, 1.0), dtype=np.float64)
    if abs(up @ n) > 0.99 * np.linalg.norm(up):
        up = np.array([0.0, 1.0, 0.0])
    e2 = up - (up @ n) * n
    e2 /= np.linalg.norm(e2)
    return np.cross(e2, n), e2


def _hits_rectangle(t, x, y, centre_c, e1_c, e2_c, size):
    """Whether the points ``t (x, y, 1)`` (camera frame) lie in front (t > 0) and within the
    rectangle of ``size`` (w, h) centred on ``centre_c`` with axes e1_c, e2_c (camera frame)."""
    dx, dy, dz = t * x - centre_c[0], t * y - centre_c[1], t - centre_c[2]
    a = np.abs(dx * e1_c[0] + dy * e1_c[1] + dz * e1_c[2])
    b = np.abs(dx * e2_c[0] + dy * e2_c[1] + dz * e2_c[2])
    return (t > 0) & (a <= 0.5 * size[0]) & (b <= 0.5 * size[1])


@dataclasses.dataclass(frozen=True)
class Mirror:
    """A specular plane (glossy floor, table, wall or glass): ``point`` on it and its front-side
    ``normal`` (world). size_m: (width, height) of a finite rectangular mirror centred on ``point``
    (height along ``up`` projected into the plane, default world +z or +y), None = unbounded.
    reflectance: specular reflectance (0..1]; glossy paint and varnish reflect a few per cent."""

    point: tuple
    normal: tuple
    reflectance: float = 0.04
    size_m: tuple | None = None
    up: tuple | None = None

    def __post_init__(self):
        n = np.asarray(self.normal, dtype=np.float64)
        object.__setattr__(self, "_q", np.asarray(self.point, dtype=np.float64))
        object.__setattr__(self, "_n", n / np.linalg.norm(n))
        if not 0.0 < self.reflectance <= 1.0:
            raise ValueError(f"mirror reflectance must be in (0, 1], got {self.reflectance}")
        if self.size_m is not None and not all(float(v) > 0 for v in self.size_m):
            raise ValueError(f"mirror size_m must be positive, got {self.size_m}")

    def reflect_point(self, X) -> np.ndarray:
        X = np.asarray(X, dtype=np.float64)
        return X - 2.0 * float((X - self._q) @ self._n) * self._n

    def reflect_vector(self, v) -> np.ndarray:
        v = np.asarray(v, dtype=np.float64)
        return v - 2.0 * float(v @ self._n) * self._n

    def in_front(self, X) -> bool:
        return float((np.asarray(X, dtype=np.float64) - self._q) @ self._n) > 0.0

    def basis(self):
        return plane_basis(self._n, self.up)

    def passes(self, C, P) -> np.ndarray:
        """Whether the sight lines from the camera centre C (3,) to virtual points P (N, 3) cross the
        mirror within its extent (all True for an unbounded mirror)."""
        P = np.atleast_2d(np.asarray(P, dtype=np.float64))
        if self.size_m is None:
            return np.ones(len(P), bool)
        C = np.asarray(C, dtype=np.float64)
        d = P - C
        with np.errstate(divide="ignore", invalid="ignore"):
            t = ((self._q - C) @ self._n) / (d @ self._n)
        X = C + t[:, None] * d - self._q
        e1, e2 = self.basis()
        return (t > 0) & (np.abs(X @ e1) <= 0.5 * self.size_m[0]) & (np.abs(X @ e2) <= 0.5 * self.size_m[1])

    def describe(self) -> dict:
        d = {"point_m": list(map(float, self._q)), "normal": list(map(float, self._n)),
             "reflectance": float(self.reflectance)}  # fmt: skip
        if self.size_m is not None:
            d["size_m"] = list(map(float, self.size_m))
        return d


@dataclasses.dataclass
class LED:
    """One light source in the scene: an LED disc, or a rectangular panel (a lit window or doorway,
    a wall light) when ``rect_m`` is set.

    index: unique index within the scene. led_id: line-code ID (-1 for illumination LEDs).
    kind: "occ" (2FSOOK), "tone", "illumination" or "reflection". position_m: centre (world, m).
    normal: unit emission axis (default straight down). radiance_e_per_s: electrons per second
    collected by a fully covered pixel on the optical axis facing the LED head-on while it is on
    (the mean over the disc when it has an emission profile).
    lambertian_m: Lambertian order m (1 = ideal diffuser). waveform: a :class:`Waveform`.
    profile: :class:`occjax.sim.emission.EmissionProfile` of a disc, None = uniform.
    rect_m: (width, height) of a rectangular panel (m): width along ``basis()[0]``, height along
    ``basis()[1]``, which is ``rect_up`` (world direction, default +z, or +y for a horizontal
    panel) projected into the panel's plane. diameter_m is then its diagonal.
    mirror: the :class:`Mirror` a virtual (mirrored) LED is seen in: only from the mirror's front
    side, and only through its extent. reflection_of: index of the source LED of a mirror image,
    -1 otherwise (see :func:`mirror_led`).
    """

    index: int
    led_id: int
    kind: str
    position_m: np.ndarray
    diameter_m: float
    waveform: object
    radiance_e_per_s: float
    lambertian_m: float = 1.0
    normal: np.ndarray = dataclasses.field(default_factory=lambda: np.array([0.0, 0.0, -1.0]))
    profile: object = None
    rect_m: tuple | None = None
    rect_up: tuple | None = None
    mirror: Mirror | None = None
    reflection_of: int = -1
    rgb: tuple | None = None

    def __post_init__(self):
        self.position_m = np.asarray(self.position_m, dtype=np.float64)
        n = np.asarray(self.normal, dtype=np.float64)
        self.normal = n / np.linalg.norm(n)
        if self.rect_m is not None:
            w, h = map(float, self.rect_m)
            if not (w > 0 and h > 0):
                raise ValueError(f"LED {self.index}: rect_m must be two positive sizes, got {self.rect_m}")
            if self.profile is not None:
                raise ValueError(f"LED {self.index}: an emission profile needs a disc (rect_m is set)")
            self.rect_m = (w, h)
            self.diameter_m = math.hypot(w, h)
        if not self.diameter_m > 0:
            raise ValueError(f"LED {self.index}: diameter_m must be positive")

    def basis(self):
        """Two unit vectors spanning the LED plane (for a panel: across, then along ``rect_up``)."""
        n = self.normal
        if self.rect_m is not None:
            return plane_basis(n, self.rect_up)
        a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        e1 = np.cross(n, a)
        e1 /= np.linalg.norm(e1)
        return e1, np.cross(n, e1)

    def seen_from(self, C) -> bool:
        """False when a mirror image is looked at from behind its mirror."""
        return self.mirror is None or self.mirror.in_front(C)

    def rim(self, n: int = 128) -> np.ndarray:
        """(n, 3) world points on the outline (disc rim, or a panel's perimeter)."""
        key = (n, self.diameter_m, *self.position_m, *self.normal)
        cache = self.__dict__.setdefault("_rim_cache", {})
        if key not in cache:
            e1, e2 = self.basis()
            t = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
            cache.clear()
            if self.rect_m is None:
                r = 0.5 * self.diameter_m
                cache[key] = self.position_m + r * (np.cos(t)[:, None] * e1 + np.sin(t)[:, None] * e2)
            else:  # the square's perimeter stretched to the panel: (a, b) on the unit square's edge
                c, s_ = np.cos(t), np.sin(t)
                k = 1.0 / np.maximum(np.abs(c), np.abs(s_))
                a, b = 0.5 * self.rect_m[0] * c * k, 0.5 * self.rect_m[1] * s_ * k
                cache[key] = self.position_m + a[:, None] * e1 + b[:, None] * e2
        return cache[key]

    def area_points(self, unit_disc: np.ndarray) -> np.ndarray:
        """World points evenly covering the source: the disc from ``unit_disc`` (n, 2) points of the
        unit disc, a panel from a 16 x 16 grid."""
        e1, e2 = self.basis()
        if self.rect_m is None:
            r = 0.5 * self.diameter_m
            return self.position_m + r * (unit_disc[:, :1] * e1 + unit_disc[:, 1:] * e2)
        g = (np.arange(16) + 0.5) / 16 - 0.5
        a, b = (x.ravel() for x in np.meshgrid(g * self.rect_m[0], g * self.rect_m[1]))
        return self.position_m + a[:, None] * e1 + b[:, None] * e2


def mirror_led(led: LED, index: int, mirror: Mirror) -> LED:
    """The virtual image of ``led`` in a plane mirror (a glossy floor, table or wall): position and
    emission axis reflected in the plane, ``X' = X - 2 ((X - q) . n) n``, radiance times the
    mirror's specular reflectance, and the same waveform object (the same modulation, on the same
    clock). It is seen only from the mirror's front side and through the mirror's extent."""
    if not mirror.in_front(led.position_m):
        raise ValueError(f"LED {led.index} lies behind the mirror plane")
    up = None if led.rect_up is None else mirror.reflect_vector(led.rect_up)
    return LED(index, led.led_id, "reflection", mirror.reflect_point(led.position_m), led.diameter_m, led.waveform,
               led.radiance_e_per_s * float(mirror.reflectance), led.lambertian_m, mirror.reflect_vector(led.normal),
               led.profile, led.rect_m, up, mirror, led.index, led.rgb)  # fmt: skip


def ellipse_from_points(uv: np.ndarray):
    """Least-squares conic through (N, 2) points -> (cu, cv, a, b, angle): centre, semi-axes a >= b
    (px) and the angle (rad, in [0, pi)) of the major axis from +u towards +v. Exact for points on
    an ellipse."""
    m = uv.mean(0)
    s = uv.std(0).mean() + 1e-12
    x, y = ((uv - m) / s).T
    D = np.stack([x * x, x * y, y * y, x, y, np.ones_like(x)], -1)
    A, B, Cc, Dd, E, F = np.linalg.svd(D, full_matrices=False)[2][-1]
    M = np.array([[A, B / 2], [B / 2, Cc]])
    c = np.linalg.solve(2 * M, [-Dd, -E])
    Fc = A * c[0] ** 2 + B * c[0] * c[1] + Cc * c[1] ** 2 + Dd * c[0] + E * c[1] + F
    lam, vec = np.linalg.eigh(M)
    axes = np.sqrt(np.maximum(-Fc / lam, 0.0))
    order = np.argsort(-axes)
    a, b = axes[order] * s
    v = vec[:, order[0]]
    angle = math.atan2(v[1], v[0]) % math.pi
    return c[0] * s + m[0], c[1] * s + m[1], float(a), float(b), float(angle)


@dataclasses.dataclass
class LedGeometry:
    """Where one LED lands in one frame (pixels; NaN where not applicable)."""

    in_front: bool
    facing: bool
    u_px: float
    v_px: float
    ellipse: tuple  # (cu, cv, a, b, angle)
    bbox: tuple  # (u0, v0, u1, v1) float extent of the rim projection
    distance_m: float
    cos_phi: float  # irradiance angle at the LED (normal vs direction to camera)
    cos_theta: float  # incidence angle at the camera (optical axis vs direction to LED)

    @property
    def renderable(self) -> bool:
        return self.in_front and self.facing


def led_geometry(led: LED, camera: CameraModel, pose: Pose, n_rim: int = 128) -> LedGeometry:
    """Projection of the LED's centre and rim for a camera pose."""
    d = pose.C - led.position_m
    dist = float(np.linalg.norm(d))
    cos_phi = float(led.normal @ d / dist)
    Xc = pose.R_cw @ led.position_m + pose.tvec
    cos_theta = float(Xc[2] / np.linalg.norm(Xc))
    rim_uv, rim_z = project_points(led.rim(n_rim), camera, pose)
    in_front = bool(np.all(rim_z > 1e-6))
    facing = cos_phi > 1e-9 and led.seen_from(pose.C)
    nan = float("nan")
    if not in_front:
        return LedGeometry(False, facing, nan, nan, (nan,) * 5, (nan,) * 4, dist, cos_phi, cos_theta)
    c_uv, _ = project_points(led.position_m[None], camera, pose)
    ell = ellipse_from_points(rim_uv)
    bbox = (*rim_uv.min(0), *rim_uv.max(0))
    return LedGeometry(
        True, facing, float(c_uv[0, 0]), float(c_uv[0, 1]), ell, tuple(map(float, bbox)), dist, cos_phi, cos_theta
    )


def _ray_weights(led: LED, camera: CameraModel, pose: Pose, u, v):
    """For pixel positions u, v (same shape): radiometric weight of the LED along each ray
    (cos^(m-1) phi cos^4 theta where the ray hits the disc, else 0)."""
    xd = (u - camera.cx) / camera.fx
    yd = (v - camera.cy) / camera.fy
    if any(camera.distortion):
        xn = undistort(np.stack([xd, yd], -1), *camera.distortion)
        x, y = xn[..., 0], xn[..., 1]
    else:
        x, y = xd, yd
    # ray (x, y, 1) in the camera frame against the LED plane through P_c with normal n_c
    n0, n1, n2 = pose.R_cw @ led.normal
    px, py, pz = pose.R_cw @ led.position_m + pose.tvec
    denom = n0 * x + n1 * y + n2
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = (px * n0 + py * n1 + pz * n2) / denom
    if led.rect_m is None:
        r2 = (lam * x - px) ** 2 + (lam * y - py) ** 2 + (lam - pz) ** 2
        inside = (lam > 0) & (r2 <= (0.5 * led.diameter_m) ** 2)
    else:
        e1, e2 = (pose.R_cw @ e for e in led.basis())
        inside = _hits_rectangle(lam, x, y, (px, py, pz), e1, e2, led.rect_m)
    norm2 = x * x + y * y + 1.0
    w = 1.0 / (norm2 * norm2)  # cos^4 theta
    if led.lambertian_m != 1.0:
        cos_phi = np.clip(-denom / np.sqrt(norm2), 0.0, 1.0)  # facing LEDs have n . ray < 0
        w = w * cos_phi ** (led.lambertian_m - 1.0)
    if led.profile is not None:
        w = w * led.profile.radiance(np.minimum(r2 / (0.5 * led.diameter_m) ** 2, 1.0))
    if led.mirror is not None and led.mirror.size_m is not None:  # seen through the mirror's extent
        m = led.mirror
        q = pose.R_cw @ m._q + pose.tvec
        m0, m1, m2 = pose.R_cw @ m._n
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (q[0] * m0 + q[1] * m1 + q[2] * m2) / (m0 * x + m1 * y + m2)
        e1, e2 = (pose.R_cw @ e for e in m.basis())
        inside = inside & _hits_rectangle(t, x, y, q, e1, e2, m.size_m)
    return np.where(inside, w, 0.0)


def render_led_patch(led: LED, camera: CameraModel, pose: Pose, geom: LedGeometry, supersample: int = 4):
    """Blurred radiometric coverage of one LED: (patch (h, w) float, u0, v0) with the patch's top-left
    pixel at (u0, v0), already cropped to the image; None when nothing lands in the image.

    Each pixel is the mean weight of ``supersample**2`` rays over the pixel's square where the disc
    edge passes (pixels whose 5x5 neighbourhood is all inside or all outside take the centre ray);
    then the PSF: the Gaussian core, plus the veiling-glare tail when ``camera.glare`` is set (the
    patch then reaches ``glare.radius_px`` beyond the disc, and light from the parts of the disc
    outside the image scatters in). Multiply by the LED's radiance and on-time to get electrons.
    """
    if not geom.renderable:
        return None
    glare = camera.glare if camera.glare is not None and camera.glare.fraction > 0 else None
    ext = glare.radius_px if glare is not None else 0
    pad = int(math.ceil(4.0 * camera.psf_sigma_px)) + 2
    u_lo, v_lo, u_hi, v_hi = geom.bbox
    u0 = max(int(math.floor(u_lo)) - pad, -pad - ext)
    v0 = max(int(math.floor(v_lo)) - pad, -pad - ext)
    u1 = min(int(math.ceil(u_hi)) + pad + 1, camera.width + pad + ext)
    v1 = min(int(math.ceil(v_hi)) + pad + 1, camera.height + pad + ext)
    if u1 + ext <= max(u0, 0) or v1 + ext <= max(v0, 0) or u0 - ext >= camera.width or v0 - ext >= camera.height:
        return None
    uu, vv = np.meshgrid(np.arange(u0, u1, dtype=np.float64), np.arange(v0, v1, dtype=np.float64))
    w_c = _ray_weights(led, camera, pose, uu, vv)
    small = geom.ellipse[3] < 4.0
    if supersample > 1:
        mask = (w_c > 0).astype(np.uint8)
        k = np.ones((5, 5), np.uint8)
        edge = np.ones_like(mask, bool) if small else cv2.dilate(mask, k) != cv2.erode(mask, k)
        if edge.any():
            iy, ix = np.nonzero(edge)
            o = (np.arange(supersample) + 0.5) / supersample - 0.5
            ou, ov = np.meshgrid(o, o)
            su = uu[iy, ix][:, None] + ou.ravel()[None]
            sv = vv[iy, ix][:, None] + ov.ravel()[None]
            w_c = w_c.copy()
            w_c[iy, ix] = _ray_weights(led, camera, pose, su, sv).mean(-1)
    core = w_c
    if camera.psf_sigma_px > 0:
        core = cv2.GaussianBlur(w_c, (0, 0), camera.psf_sigma_px, borderType=cv2.BORDER_CONSTANT)
    if glare is not None:  # PSF = (1 - f) core + f tail, the tail over the patch grown by R
        R = glare.radius_px
        full = glare.fraction * glare.convolve(w_c)
        full[R : R + core.shape[0], R : R + core.shape[1]] += (1.0 - glare.fraction) * core
        core, u0, v0, u1, v1 = full, u0 - R, v0 - R, u1 + R, v1 + R
    cu0, cv0 = max(u0, 0), max(v0, 0)
    cu1, cv1 = min(u1, camera.width), min(v1, camera.height)
    if cu1 <= cu0 or cv1 <= cv0:
        return None
    patch = core[cv0 - v0 : cv1 - v0, cu0 - u0 : cu1 - u0]
    return patch, cu0, cv0

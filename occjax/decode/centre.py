"""Sub-pixel LED centre that the rolling-shutter bands cannot move.

Why the paper's centre is off by 1-6 px: it takes the centre of the thresholded contour, whose
top and bottom ends fall wherever the first and last bright band happen to be. Here only the
*left and right* edges of each bright row are used: every pixel of a row is exposed at the same
time, so within one row the disc is uniformly bright and its two edges sit on the disc outline
whatever the band phase. Each row's edges are found at half of that row's own level (sub-pixel,
linear interpolation), rows too dark to measure are skipped, and a circle (or, where it fits
clearly better, an ellipse) is fitted to the edge points, trimming points pulled inside by an
occluder. The fit's curvature fixes the centre along the readout axis. The edges and the plain
circle fit run batched over all regions in :mod:`occjax.decode.measure`; this module holds the
robust per-region fit (LMedS start, geometric refinement, ellipse test) and the conic helpers.
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np


@dataclasses.dataclass(frozen=True)
class Outline:
    """Fitted outline in crop pixels; ``conic`` gives its (6,) A, B, C, D, E, F of
    A x^2 + B xy + C y^2 + D x + E y + F = 0."""

    cx: float
    cy: float
    a: float  # semi-major (px)
    b: float  # semi-minor (px)
    angle_rad: float
    rms_px: float
    n_points: int
    kind: str  # "circle" | "ellipse"

    @property
    def radius(self) -> float:
        return math.sqrt(self.a * self.b)

    @property
    def conic(self) -> np.ndarray:
        return conic_of(self.cx, self.cy, self.a, self.b, self.angle_rad)


def _circle_lsq(x, y, w):
    """Weighted algebraic (Kasa) circle then one Gauss-Newton step on geometric distance."""
    A = np.stack([x, y, np.ones_like(x)], axis=1)
    Aw = A * w[:, None]
    sol = np.linalg.solve(Aw.T @ A + 1e-12 * np.eye(3), Aw.T @ (x * x + y * y))
    cx, cy = sol[0] / 2, sol[1] / 2
    r = math.sqrt(max(sol[2] + cx * cx + cy * cy, 1e-12))
    p = np.array([cx, cy, r])
    for _ in range(1):
        dx, dy = x - p[0], y - p[1]
        d = np.maximum(np.hypot(dx, dy), 1e-9)
        J = np.stack([-dx / d, -dy / d, -np.ones_like(d)], axis=1)
        Jw = J * w[:, None]
        p = p - np.linalg.solve(Jw.T @ J + 1e-12 * np.eye(3), Jw.T @ (d - p[2]))
    return p


def _lmeds_inliers(x, y, r_max: float, n_samples: int = 96):
    """Least-median-of-squares circle from random point triples (vectorised): the inliers of the
    best one. Tolerates up to ~50 % outliers, e.g. an occluder's straight edge (circles larger
    than ``r_max``, which a straight edge would give, are not candidates)."""
    n = x.size
    rng = np.random.default_rng(n)
    idx = rng.integers(0, n, size=(n_samples, 3))
    ax, ay, bx, by, cx, cy = x[idx[:, 0]], y[idx[:, 0]], x[idx[:, 1]], y[idx[:, 1]], x[idx[:, 2]], y[idx[:, 2]]
    d = 2 * (ax * (by - cy) + bx * (cy - ay) + cx * (ay - by))
    ok = np.abs(d) > 1e-6
    d = np.where(ok, d, 1.0)
    a2, b2, c2 = ax * ax + ay * ay, bx * bx + by * by, cx * cx + cy * cy
    ux = (a2 * (by - cy) + b2 * (cy - ay) + c2 * (ay - by)) / d
    uy = (a2 * (cx - bx) + b2 * (ax - cx) + c2 * (bx - ax)) / d
    r = np.hypot(ax - ux, ay - uy)
    res = np.abs(np.hypot(x[None, :] - ux[:, None], y[None, :] - uy[:, None]) - r[:, None])  # (S, n)
    q = np.where(ok & (r < r_max), np.median(res, axis=1), np.inf)
    b = int(np.argmin(q))
    if not np.isfinite(q[b]):
        return np.ones(n, bool)
    scale = max(1.4826 * float(q[b]), 0.2)
    return res[b] < 3.0 * scale


def fit_outline(x, y, w, *, n_trim: int = 2, min_points: int = 6) -> Outline | None:
    """Robust circle (or ellipse) through edge points (crop px). None if too few points."""
    if x.size < min_points:
        return None
    keep = np.ones(x.size, bool)
    if x.size >= 12:
        # a plain fit that explains (almost) every point needs no robust start; else (occluder) LMedS
        p0 = _circle_lsq(x, y, w)
        res0 = np.abs(np.hypot(x - p0[0], y - p0[1]) - p0[2])
        if np.mean(res0 < 0.75) < 0.9:
            r_max = 0.75 * max(float(np.ptp(x)), float(np.ptp(y)), 1.0)
            keep = _lmeds_inliers(x, y, r_max)
            if keep.sum() < min_points:
                keep = np.ones(x.size, bool)
    p = None
    for _ in range(n_trim + 1):
        if keep.sum() < min_points:
            break
        p = _circle_lsq(x[keep], y[keep], w[keep])
        res = np.hypot(x - p[0], y - p[1]) - p[2]
        s = max(1.4826 * float(np.median(np.abs(res[keep]))), 0.15)
        new = (res > -3.0 * s) & (res < 4.0 * s)  # occluders pull points inside: trim harder there
        if np.array_equal(new, keep):
            break
        keep = new
    if p is None or not np.all(np.isfinite(p)) or p[2] <= 0:
        return None
    cx, cy, r = (float(v) for v in p)
    res = np.hypot(x[keep] - cx, y[keep] - cy) - r
    rms_c = float(np.sqrt(np.mean(res**2)))
    out = Outline(cx, cy, r, r, 0.0, rms_c, int(keep.sum()), "circle")
    if keep.sum() >= 30:
        e = _ellipse_all(x[keep], y[keep])
        if e is not None:
            ex, ey, a, b, th, rms_e, _ = e
            near = math.hypot(ex - cx, ey - cy) < 0.3 * r and 0.7 * r < math.sqrt(a * b) < 1.3 * r
            n_in = int(keep.sum())
            # F test of the 5-parameter ellipse against the 3-parameter circle
            f_test = ((rms_c**2 - rms_e**2) * n_in / 2) / max(rms_e**2 * n_in / max(n_in - 5, 1), 1e-12)
            if b / a < 0.97 and f_test > 20.0 and near:
                out = Outline(float(ex), float(ey), float(a), float(b), th, rms_e, n_in, "ellipse")
    if out.kind == "circle" and x.size >= 30:
        # a strongly elliptic disc (a tilted view: axes 69 x 42 px on the phone renders) pulls the
        # circle 20+ px off and its trimming keeps arcs that look round, so the test above, which
        # wants the ellipse near that circle, fails; an ellipse through *all* points that explains
        # them (>= 90 % within 0.75 px; an occluder's chord would not fit) is the outline then
        e = _ellipse_all(x, y)
        if e is not None and e[3] / e[2] < 0.97 and e[6] >= 0.9 and e[5] < 0.5 * rms_c:
            out = Outline(*(float(v) for v in e[:6]), int(x.size), "ellipse")
    return out


def _ellipse_all(x, y):
    """cv2.fitEllipseDirect through the points: (cx, cy, a, b, angle, rms distance, share within
    0.75 px) or None."""
    pts = np.stack([x, y], axis=1).astype(np.float32)
    try:
        (ex, ey), (d1, d2), ang = cv2.fitEllipseDirect(pts)
    except cv2.error:
        return None
    a, b = max(d1, d2) / 2, min(d1, d2) / 2
    if not (np.isfinite([ex, ey, a, b]).all() and b > 0):
        return None
    th = math.radians(ang) + (0.0 if d1 >= d2 else math.pi / 2)
    c, s_ = math.cos(th), math.sin(th)
    dx, dy = x - ex, y - ey
    u, v_ = c * dx + s_ * dy, -s_ * dx + c * dy
    rho = np.sqrt((u / a) ** 2 + (v_ / b) ** 2)
    res = np.abs(np.hypot(dx, dy) * (1 - 1 / np.maximum(rho, 1e-9)))
    return ex, ey, a, b, th, float(np.sqrt(np.mean(res**2))), float(np.mean(res < 0.75))


def conic_of(cx: float, cy: float, a: float, b: float, th: float) -> np.ndarray:
    """Conic coefficients (A, B, C, D, E, F) of the ellipse with centre, semi-axes and angle."""
    c, s_ = math.cos(th), math.sin(th)
    A = (c / a) ** 2 + (s_ / b) ** 2
    B = 2 * c * s_ * (1 / a**2 - 1 / b**2)
    C = (s_ / a) ** 2 + (c / b) ** 2
    return np.array([A, B, C, -2 * A * cx - B * cy, -B * cx - 2 * C * cy, A * cx * cx + B * cx * cy + C * cy * cy - 1])

"""Closed-form pose (and focal) initialisation from LED centres; no iterative solve.

Two inits, both vmappable and masked (``mask`` (N,) bool for padded LEDs):

- :func:`homography_init`: DLT homography of the (near-)coplanar LEDs in their best-fit plane,
  focal length from the two orthonormality constraints of ``K^-1 H = lambda [r1 r2 t]``
  (Zhang's constraints with fx = fy and a known principal point), then the pose from the
  decomposed homography. Needs >= 4 LEDs. The focal constraints vanish for a camera parallel to
  the LED plane (h31 = h32 = 0): the focal length is then unobservable and the fallback is used.
- :func:`similarity_init`: rectify the rays with gyroscope roll/pitch (or assume level), then a
  2D similarity (Umeyama) between LED xy and rectified normalised image points gives yaw, height
  and xy. Needs >= 2 LEDs at one height; any tilt error is left to the solver.

Conventions: :mod:`occjax.geometry`. Returns ``(R_cw (3,3), C (3,), focal_px ())``.
"""

from __future__ import annotations

import jax.numpy as jnp

from occjax.geometry.rotation import attitude_to_R_wc, rot_z


def _masked_mean(x, w):
    return jnp.sum(x * w[:, None], 0) / jnp.maximum(jnp.sum(w), 1e-12)


def _polar(M):
    """Closest proper rotation to M (3, 3)."""
    U, _, Vt = jnp.linalg.svd(M)
    d = jnp.sign(jnp.linalg.det(U @ Vt))
    return U @ jnp.diag(jnp.array([1.0, 1.0, 0.0]) + jnp.array([0.0, 0.0, 1.0]) * d) @ Vt


def plane_frame(led_world, mask):
    """Best-fit plane of the valid LEDs: centroid (3,), basis E (3, 3) with columns e1, e2, normal."""
    w = mask.astype(jnp.float64)
    P0 = _masked_mean(led_world, w)
    X = (led_world - P0) * w[:, None]
    S = X.T @ X + 1e-18 * jnp.eye(3)
    _, V = jnp.linalg.eigh(S)  # ascending
    e1, e2 = V[:, 2], V[:, 1]
    e3 = jnp.cross(e1, e2)
    # orient the normal towards world +z (ceiling plane normal points up) for a stable basis
    s = jnp.where(e3[2] < 0, -1.0, 1.0)
    e2, e3 = e2 * s, e3 * s
    return P0, jnp.stack([e1, e2, e3], 1)


def homography_init(image_points, led_world, mask, focal_px, cx, cy, estimate_focal=True):
    """DLT homography init. Returns (R_cw, C, focal_px, ok) where ok says the init is usable."""
    w = mask.astype(jnp.float64)
    P0, E = plane_frame(led_world, mask)
    ab = (led_world - P0) @ E[:, :2]  # (N, 2) plane coordinates
    sa = jnp.sqrt(jnp.sum(w[:, None] * ab**2) / jnp.maximum(jnp.sum(w), 1.0)) + 1e-12
    ab = ab / sa
    f0 = jnp.asarray(focal_px, jnp.float64)
    xy = (image_points - jnp.stack([cx, cy])) / f0
    X, Y = ab[:, 0], ab[:, 1]
    x, y = xy[:, 0], xy[:, 1]
    o, z = jnp.ones_like(X), jnp.zeros_like(X)
    r1 = jnp.stack([X, Y, o, z, z, z, -x * X, -x * Y, -x], 1)
    r2 = jnp.stack([z, z, z, X, Y, o, -y * X, -y * Y, -y], 1)
    M = jnp.concatenate([r1 * w[:, None], r2 * w[:, None]], 0)
    _, s, Vt = jnp.linalg.svd(M, full_matrices=False)
    H = Vt[-1].reshape(3, 3)
    # focal: with H ~ diag(g, g, 1) [r1 r2 t], g = f / f0: a_k / g^2 + b_k = 0
    a1 = H[0, 0] * H[0, 1] + H[1, 0] * H[1, 1]
    b1 = H[2, 0] * H[2, 1]
    a2 = H[0, 0] ** 2 + H[1, 0] ** 2 - H[0, 1] ** 2 - H[1, 1] ** 2
    b2 = H[2, 0] ** 2 - H[2, 1] ** 2
    inv_g2 = -(a1 * b1 + a2 * b2) / jnp.maximum(a1**2 + a2**2, 1e-300)
    g = jnp.sqrt(1.0 / jnp.where(inv_g2 > 0, inv_g2, 1.0))
    g_ok = (inv_g2 > 0) & (g > 0.33) & (g < 3.0) & estimate_focal
    g = jnp.where(g_ok, g, 1.0)
    Mn = jnp.diag(jnp.array([1.0, 1.0, 0.0]) / g + jnp.array([0.0, 0.0, 1.0])) @ H
    m1, m2, m3 = Mn[:, 0], Mn[:, 1], Mn[:, 2]
    lam = 2.0 / (jnp.linalg.norm(m1) + jnp.linalg.norm(m2))
    lam = jnp.where(m3[2] < 0, -lam, lam)  # plane origin in front of the camera
    q1, q2, tp = lam * m1, lam * m2, lam * m3
    Rp = _polar(jnp.stack([q1, q2, jnp.cross(q1, q2)], 1))
    tp = tp * sa  # undo plane-coordinate scaling (translation only)
    R_cw = Rp @ E.T
    C = P0 - R_cw.T @ tp
    n_valid = jnp.sum(mask)
    ok = (n_valid >= 4) & jnp.all(jnp.isfinite(R_cw)) & jnp.all(jnp.isfinite(C))
    ok = ok & (s[-2] > 1e-9 * s[0])
    return R_cw, C, f0 * g, ok


def similarity_init(image_points, led_world, mask, focal_px, cx, cy, roll=0.0, pitch=0.0):
    """Tilt-compensated 2D similarity init (>= 2 LEDs). Returns (R_cw, C, focal_px, ok)."""
    w = mask.astype(jnp.float64)
    f = jnp.asarray(focal_px, jnp.float64)
    xy = (image_points - jnp.stack([cx, cy])) / f
    ray = jnp.concatenate([xy, jnp.ones_like(xy[:, :1])], 1)
    Rt = attitude_to_R_wc(roll, pitch)  # tilt only; level frame shares yaw
    rl = ray @ Rt.T
    q = rl[:, :2] / rl[:, 2:3]  # level normalised coordinates = Rz(-yaw) (P - C)_xy / H
    P = led_world[:, :2]
    qm, Pm = _masked_mean(q, w), _masked_mean(P, w)
    qc, Pc = (q - qm) * w[:, None], (P - Pm) * w[:, None]
    # q = s Rot(-yaw) (P - C): fit q ~ s R2 P + c (Umeyama, no reflection)
    Sxy = qc.T @ Pc
    ang = jnp.arctan2(Sxy[1, 0] - Sxy[0, 1], Sxy[0, 0] + Sxy[1, 1])  # rotation P -> q
    scale = (jnp.cos(ang) * (Sxy[0, 0] + Sxy[1, 1]) + jnp.sin(ang) * (Sxy[1, 0] - Sxy[0, 1])) / jnp.maximum(
        jnp.sum(Pc**2), 1e-300
    )
    scale = jnp.where(scale > 1e-9, scale, 1e-9)
    yaw = -ang
    H = 1.0 / scale
    c2 = jnp.cos(ang), jnp.sin(ang)
    R2 = jnp.array([[c2[0], -c2[1]], [c2[1], c2[0]]])
    Cxy = Pm - R2.T @ qm / scale
    zl = jnp.sum(led_world[:, 2] * w) / jnp.maximum(jnp.sum(w), 1.0)
    C = jnp.concatenate([Cxy, (zl - H)[None]])
    R_wc = rot_z(yaw) @ Rt
    ok = (jnp.sum(mask) >= 2) & jnp.all(jnp.isfinite(C))
    return R_wc.T, C, f, ok

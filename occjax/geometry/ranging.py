"""The paper's photographic ranging from LED pairs (Le & Jang 2019, eq. 2, 4, 6-15, 22-25).

Derivation and the reading of the garbled equations: ``docs/ranging-derivation.md``.
Conventions as :mod:`occjax.geometry` (pixels u right, v down; world z up; level camera looks up;
``R_wc = Rz(yaw) Ry(pitch) Rx(roll)``). All functions are JAX, differentiable, float64 and
broadcast over leading (batch) dimensions: points are ``(..., 2)`` pixels or ``(..., 3)`` metres,
scalars are ``(...)``.

Three variants of the per-pair chain (:func:`pair_ranging`):

- ``"paper"``: eq. (6)-(15) as printed: ``h = cos(mu - Phi) AF`` with unsigned angles and the
  paper's approximate sensor normal (eq. 7-8); ``AE = I_A I_E * EF / F I_E``.
- ``"derived"``: same chain with the sign of the angle made explicit in 3D
  (``h = AF * <ray_A, up>``), the exact sensor normal ``R_wc e_z`` and the foreshortening of AB
  (``AE = t * AB``) restored.
- ``"rectified"``: rotate the image rays by the gyroscope roll/pitch into a virtual level camera
  first; then eq. (4) and (12)-(15) hold exactly for LEDs on a horizontal ceiling.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from occjax.geometry.rotation import attitude_to_R_wc, rot_z

VARIANTS = ("paper", "derived", "rectified")


def _norm(x, axis=-1):
    """NaN-safe Euclidean norm (gradient 0 at 0)."""
    sq = jnp.sum(x * x, axis)
    safe = jnp.where(sq > 0, sq, 1.0)
    return jnp.where(sq > 0, jnp.sqrt(safe), 0.0)


def world_distance(A, B):
    """Eq. (1)/(5): |AB| in metres. (..., 3), (..., 3) -> (...)."""
    return _norm(jnp.asarray(B) - jnp.asarray(A))


def pixel_distance(pA, pB):
    """Eq. (2): |I_A I_B| in pixels. (..., 2), (..., 2) -> (...)."""
    return _norm(jnp.asarray(pB) - jnp.asarray(pA))


def distance_parallel(ab_m, image_dist_px, focal_px):
    """Eq. (3)-(4): depth of an LED pair parallel to the sensor, d = AB f / I1I2 (m)."""
    return ab_m * focal_px / image_dist_px


def sensitivity_parallel(ab_m, distance_m, focal_px, pixel_error=1.0):
    """Eq. (22)-(25): distance change for a ``pixel_error`` change of the image length a.

    a = AB f / d (eq. 22-24); d' = AB f / (a - e) (eq. 25); returns d' - d (m), ~ d^2 e / (AB f).
    """
    a = ab_m * focal_px / distance_m
    return ab_m * focal_px / (a - pixel_error) - distance_m


def sensor_normal(roll, pitch, exact=True, yaw=0.0):
    """Eq. (7)-(8): world normal of the sensor plane (the optical axis) for gyroscope roll/pitch.

    The paper leaves the heading out; the normal in the LED-map frame needs it (``yaw``, rad):
    n = Rz(yaw) n(roll, pitch).

    ``exact=True``: ``R_wc e_z`` = (sin p cos r, -sin r, cos p cos r) (unit).
    ``exact=False``: the paper's n = u x v with u = (cos p, 0, -sin p), v = (0, cos r, sin r)
    (signs restored for the convention of :mod:`occjax.geometry`); equal to first order, not unit.
    """
    roll, pitch = jnp.asarray(roll, jnp.float64), jnp.asarray(pitch, jnp.float64)
    if exact:
        return attitude_to_R_wc(roll, pitch, yaw)[..., :, 2]
    u = jnp.stack([jnp.cos(pitch), jnp.zeros_like(pitch), -jnp.sin(pitch)], -1)
    v = jnp.stack([jnp.zeros_like(roll), jnp.cos(roll), jnp.sin(roll)], -1)
    n = jnp.cross(u, v)
    return jnp.einsum("...ij,...j->...i", rot_z(jnp.asarray(yaw, jnp.float64) + 0 * roll), n)


def led_line_angle(A, B, normal):
    """Eq. (9)-(11): angle mu (rad) between the LED line AB and the sensor plane with ``normal``.

    sin mu = |AB . n| / (|AB| |n|). (..., 3) x3 -> (...).
    """
    ab = jnp.asarray(B) - jnp.asarray(A)
    s = jnp.abs(jnp.sum(ab * normal, -1)) / (_norm(ab) * _norm(normal))
    return jnp.arcsin(jnp.clip(s, 0.0, 1.0))


def foot_point(pA, pB, centre):
    """Eq. (13)-(14): foot I_E of the perpendicular from the image centre I_G to the line I_A I_B.

    Vector form of the paper's slope/intercept construction (valid also for vertical lines).
    Returns (I_E (..., 2) px, t (...)) with I_E = I_A + t (I_B - I_A).
    """
    pA, pB, centre = jnp.asarray(pA), jnp.asarray(pB), jnp.asarray(centre)
    ab = pB - pA
    t = jnp.sum((centre - pA) * ab, -1) / jnp.sum(ab * ab, -1)
    return pA + t[..., None] * ab, t


def rectify_points(points_px, focal_px, cx, cy, roll, pitch):
    """Image points of a virtual level camera (same centre and yaw) from gyroscope roll/pitch.

    ray_level = Ry(pitch) Rx(roll) ray_cam; (..., N, 2) px -> (..., N, 2) px (same f, cx, cy).
    """
    points_px = jnp.asarray(points_px)
    c = jnp.stack([jnp.asarray(cx, jnp.float64), jnp.asarray(cy, jnp.float64)], -1)
    f = jnp.asarray(focal_px, jnp.float64)
    xy = (points_px - c[..., None, :]) / f[..., None, None]
    ray = jnp.concatenate([xy, jnp.ones_like(xy[..., :1])], -1)
    R = attitude_to_R_wc(roll, pitch)
    rl = jnp.einsum("...ij,...nj->...ni", R, ray)
    return rl[..., :2] / rl[..., 2:3] * f[..., None, None] + c[..., None, :]


class PairRanging(NamedTuple):
    """Per-pair quantities of eq. (6)-(15); each (...)."""

    mu: jnp.ndarray  # rad, angle between AB and the sensor plane (eq. 9-11)
    d: jnp.ndarray  # m, depth of the pair along the optical axis (eq. 6 b), = GF (eq. 12)
    AF: jnp.ndarray  # m, camera-to-A distance (eq. 6 d)
    phi: jnp.ndarray  # rad, angle between FA and the optical axis (eq. 6 e)
    h: jnp.ndarray  # m, camera height below the LED (ceiling) plane (eq. 6 f)
    E: jnp.ndarray  # (..., 3) m, anchor on the LED line (eq. 15)
    EF: jnp.ndarray  # m, camera-to-E distance (eq. 12)
    t: jnp.ndarray  # fraction of I_E along I_A I_B (eq. 13-14)


def pair_ranging(A, B, pA, pB, focal_px, cx, cy, roll=0.0, pitch=0.0, variant="paper", yaw=0.0):
    """Eq. (6)-(15) for one LED pair (broadcasts over leading dims).

    A, B: (..., 3) world m; pA, pB: (..., 2) px; focal_px, cx, cy, roll, pitch, yaw: (...) (yaw
    only enters the sensor normal of eq. 7-11, hence mu; "rectified" does not need it).
    Returns :class:`PairRanging`.
    """
    if variant not in VARIANTS:
        raise ValueError(f"pair_ranging: variant must be one of {VARIANTS}, got {variant!r}")
    A, B = jnp.asarray(A, jnp.float64), jnp.asarray(B, jnp.float64)
    pA, pB = jnp.asarray(pA, jnp.float64), jnp.asarray(pB, jnp.float64)
    f = jnp.asarray(focal_px, jnp.float64)
    centre = jnp.stack(jnp.broadcast_arrays(jnp.asarray(cx, jnp.float64), jnp.asarray(cy, jnp.float64)), -1)
    roll, pitch = jnp.asarray(roll, jnp.float64), jnp.asarray(pitch, jnp.float64)
    if variant == "rectified":
        pts = rectify_points(jnp.stack([pA, pB], -2), f, centre[..., 0], centre[..., 1], roll, pitch)
        pA, pB = pts[..., 0, :], pts[..., 1, :]
        zero = jnp.zeros_like(roll)
        roll, pitch = zero, zero
    ab = world_distance(A, B)
    n = sensor_normal(roll, pitch, exact=variant != "paper", yaw=yaw)
    mu = led_line_angle(A, B, n)
    img = pixel_distance(pA, pB)
    d = ab * jnp.cos(mu) * f / img  # eq. (6 a-b): AB' = AB cos mu, d = AB' f / I_A I_B
    rA = pixel_distance(pA, centre)
    AD = d * rA / f  # eq. (6 c)
    AF = jnp.sqrt(AD**2 + d**2)  # eq. (6 d)
    phi = jnp.arctan2(AD, d)  # eq. (6 e): cos phi = d / AF
    if variant == "paper":
        h = jnp.cos(mu - phi) * AF  # eq. (6 f) as printed
    else:
        # signed 3D form: cos of the angle between ray F->A and the LED-plane normal (world up)
        R_wc = attitude_to_R_wc(roll, pitch)
        up_c = R_wc[..., 2, :]  # world +z in camera coordinates
        ray = jnp.concatenate([pA - centre, f[..., None] * jnp.ones_like(pA[..., :1])], -1)
        h = AF * jnp.sum(ray * up_c, -1) / _norm(ray)
    IE, t = foot_point(pA, pB, centre)  # eq. (13)-(14)
    GF = d  # eq. (12 b): pair depth from the first step
    EG = pixel_distance(IE, centre) * GF / f  # eq. (12 c)
    EF = jnp.sqrt(EG**2 + GF**2)  # eq. (12 a)
    if variant == "paper":
        FIE = jnp.sqrt(f**2 + pixel_distance(IE, centre) ** 2)
        AE = t * img * EF / FIE  # eq. (15 a), signed along A->B
    else:
        AE = t * ab  # same, with the foreshortening cos(mu) of AB restored
    E = A + (AE / ab)[..., None] * (B - A)  # eq. (15 b-d): on the LED line
    return PairRanging(mu=mu, d=d, AF=AF, phi=phi, h=h, E=E, EF=EF, t=t)


def all_pairs(n: int) -> np.ndarray:
    """All K = n (n - 1) / 2 LED index pairs i < j, (K, 2) int32, in lexicographic order
    (= ``numpy.triu_indices(n, 1)``): the pair order of every per-pair array in the package."""
    i, j = np.triu_indices(int(n), 1)
    return np.stack([i, j], -1).astype(np.int32)

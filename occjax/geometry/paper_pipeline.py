"""The paper's localisation pipeline: pairwise ranging (eq. 6-15) then trilateration (eq. 16-19).

For every valid LED pair (i < j): anchor E (on the LED line, eq. 15), range EF (eq. 12) and the
camera height h below the LED plane (eq. 6). The camera height is the (weighted) mean over pairs
(the paper computes z "from the photography calculation"), the horizontal ranges
``rho = sqrt(EF^2 - (z_E - z)^2)`` go to the 2D trilateration of eq. (16)-(19).

``weights``: None (eq. 18, unweighted), ``"propagated"`` (eq. 19 with sigma_distance, sigma_x,
sigma_y of each anchor from first-order propagation of ``pixel_sigma`` through eq. 6-15), or an
array (P,) of per-pair weights (P = N (N - 1) / 2, pairs in ``numpy.triu_indices(N, 1)`` order).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from occjax.geometry.pose_init import similarity_init
from occjax.geometry.ranging import all_pairs, pair_ranging
from occjax.geometry.rotation import R_wc_to_attitude
from occjax.geometry.status import Status
from occjax.geometry.trilateration import eq19_weights, trilaterate_linear, trilaterate_refine


class PaperResult(NamedTuple):
    position_m: jnp.ndarray  # (3,)
    status: jnp.ndarray  # int32 occjax.geometry.status.Status code
    ranges_m: jnp.ndarray  # (P,) EF per pair, NaN for invalid pairs
    anchors_m: jnp.ndarray  # (P, 3) E per pair, NaN for invalid pairs


class PaperDetails(NamedTuple):
    heights_m: jnp.ndarray  # (P,) h per pair
    horizontal_ranges_m: jnp.ndarray  # (P,)
    weights: jnp.ndarray  # (P,)
    pair_mask: jnp.ndarray  # (P,) bool
    cond: jnp.ndarray  # () condition number of the trilateration system


def _pair_quantities(pa, pb, A, B, f, cx, cy, roll, pitch, variant, yaw):
    r = pair_ranging(A, B, pa, pb, f, cx, cy, roll, pitch, variant, yaw)
    return jnp.stack([r.EF, r.E[0], r.E[1], r.h])


def _details_impl(
    image_points,
    led_world,
    mask,
    focal_px,
    roll,
    pitch,
    cx,
    cy,
    weights=None,
    pixel_sigma=1.0,
    variant="paper",
    refine=False,
    yaw=None,
):
    """Full pipeline for one frame; returns (PaperResult, PaperDetails). Use jax.vmap for batches.

    yaw: heading (rad) for the sensor normal of eq. (7)-(11); None estimates it in closed form from
    the tilt-rectified image (:func:`occjax.geometry.pose_init.similarity_init`)."""
    ip = jnp.asarray(image_points, jnp.float64)
    lw = jnp.asarray(led_world, jnp.float64)
    n = ip.shape[0]
    m = jnp.ones(n, bool) if mask is None else jnp.asarray(mask, bool)
    i, j = all_pairs(n).T
    pm = m[i] & m[j]
    # keep masked pairs finite: substitute a harmless pair geometry
    safe_p = lambda p, q: jnp.where(pm[:, None], p, q)
    pa = safe_p(ip[i], jnp.array([0.0, 0.0]))
    pb = safe_p(ip[j], jnp.array([1.0, 0.0]))
    A = safe_p(lw[i], jnp.array([0.0, 0.0, 1.0]))
    B = safe_p(lw[j], jnp.array([1.0, 0.0, 1.0]))
    if yaw is None:
        R_cw = similarity_init(ip, lw, m, focal_px, cx, cy, roll, pitch)[0]
        yaw = R_wc_to_attitude(R_cw.T)[2]
    args = (focal_px, cx, cy, roll, pitch, variant, yaw)
    r = pair_ranging(A, B, pa, pb, focal_px, cx, cy, roll, pitch, variant, yaw)
    EF, Ex, Ey, zE, h = r.EF, r.E[:, 0], r.E[:, 1], r.E[:, 2], r.h
    if isinstance(weights, str):
        if weights != "propagated":
            raise ValueError(f"paper_pipeline: weights must be None, 'propagated' or an array, got {weights!r}")
        jac = jax.vmap(jax.jacfwd(_pair_quantities, argnums=(0, 1)), in_axes=(0, 0, 0, 0) + (None,) * 7)
        Ja, Jb = jac(pa, pb, A, B, *args)  # (P, 4, 2) each
        var = (jnp.sum(Ja**2, -1) + jnp.sum(Jb**2, -1)) * pixel_sigma**2  # (P, 4)
        sd = jnp.sqrt(var)
        w = eq19_weights(sd[:, 0], sd[:, 1:3])
        wz = 1.0 / jnp.maximum(var[:, 3], 1e-300)
    elif weights is None:
        w = jnp.ones(i.shape[0])
        wz = w
    else:
        w = jnp.asarray(weights, jnp.float64)
        wz = w**2
    w = jnp.where(pm, w, 0.0)
    wz = jnp.where(pm, wz, 0.0)
    z = jnp.sum(wz * (zE - h)) / jnp.maximum(jnp.sum(wz), 1e-300)
    d2 = EF**2 - (zE - z) ** 2  # clipped at 0 (rho 0); the double where keeps d rho / d input finite there (0)
    rho = jnp.where(d2 > 0, jnp.sqrt(jnp.where(d2 > 0, d2, 1.0)), 0.0)
    anchors = jnp.stack([Ex, Ey], -1)
    tri = trilaterate_refine if refine else trilaterate_linear
    res = tri(anchors, rho, pm, w)
    pos = jnp.concatenate([res.position, z[None]])
    status = jnp.where((res.status == Status.ok) & ~jnp.all(jnp.isfinite(pos)), Status.nonfinite, res.status)
    status = status.astype(jnp.int32)
    nan = jnp.nan
    out = PaperResult(
        position_m=pos,
        status=status,
        ranges_m=jnp.where(pm, EF, nan),
        anchors_m=jnp.where(pm[:, None], jnp.stack([Ex, Ey, zE], -1), nan),
    )
    return out, PaperDetails(h, rho, w, pm, res.cond)


@functools.lru_cache(maxsize=64)
def _jitted(weights_key, variant, refine, yaw_given):
    def f(ip, lw, m, foc, roll, pitch, cx, cy, warr, ps, yaw):
        w = warr if weights_key == "array" else weights_key
        return _details_impl(ip, lw, m, foc, roll, pitch, cx, cy, w, ps, variant, refine, yaw if yaw_given else None)

    return jax.jit(f)


def paper_pipeline_details(
    image_points,
    led_world,
    mask,
    focal_px,
    roll,
    pitch,
    cx,
    cy,
    weights=None,
    pixel_sigma=1.0,
    variant="paper",
    refine=False,
    yaw=None,
):
    """Full pipeline for one frame (jitted); returns (PaperResult, PaperDetails).

    yaw: heading (rad) for the sensor normal of eq. (7)-(11); None estimates it in closed form from
    the tilt-rectified image (:func:`occjax.geometry.pose_init.similarity_init`)."""
    if weights is None or isinstance(weights, str):
        if weights not in (None, "propagated"):
            raise ValueError(f"paper_pipeline: weights must be None, 'propagated' or an array, got {weights!r}")
        key, warr = weights, jnp.zeros(())
    else:
        key, warr = "array", jnp.asarray(weights, jnp.float64)
    if variant not in ("paper", "derived", "rectified"):
        raise ValueError(f"paper_pipeline: variant must be 'paper', 'derived' or 'rectified', got {variant!r}")
    ip = jnp.asarray(image_points, jnp.float64)
    if ip.ndim != 2 or ip.shape[1] != 2:
        raise ValueError(f"paper_pipeline: image_points must be (N, 2) px, got shape {ip.shape}")
    m = jnp.ones(ip.shape[0], bool) if mask is None else jnp.asarray(mask, bool)
    a = lambda x: jnp.asarray(x, jnp.float64)
    fn = _jitted(key, variant, bool(refine), yaw is not None)
    return fn(
        ip,
        a(led_world),
        m,
        a(focal_px),
        a(roll),
        a(pitch),
        a(cx),
        a(cy),
        warr,
        a(pixel_sigma),
        a(0.0 if yaw is None else yaw),
    )


def paper_pipeline(image_points, led_world, mask, focal_px, roll, pitch, cx, cy, **options) -> PaperResult:
    """The paper's pipeline for one frame -> (position_m (3,), status, ranges_m (P,), anchors_m (P, 3)).

    image_points (N, 2) px, led_world (N, 3) m, mask (N,) bool, focal_px (known), gyroscope roll
    and pitch (rad, convention of occjax.geometry), principal point cx, cy (px). ``variant``:
    "paper" (eq. 6-15 as printed), "derived" or "rectified" (see :mod:`occjax.geometry.ranging`).
    Needs >= 3 LEDs (>= 3 non-collinear anchors); status: occjax.geometry.status.Status codes.
    options: weights, pixel_sigma, variant, refine, yaw of :func:`paper_pipeline_details`.
    """
    return paper_pipeline_details(image_points, led_world, mask, focal_px, roll, pitch, cx, cy, **options)[0]


@functools.lru_cache(maxsize=32)
def _batched(weights, variant, refine):
    f = lambda a, b, c, d, e, g, h, k, s: _details_impl(a, b, c, d, e, g, h, k, weights, s, variant, refine)[0]
    return jax.jit(jax.vmap(f))


def paper_pipeline_batch(
    image_points,
    led_world,
    mask,
    focal_px,
    roll,
    pitch,
    cx,
    cy,
    weights=None,
    pixel_sigma=1.0,
    variant="paper",
    refine=False,
) -> PaperResult:
    """jit(vmap) of :func:`paper_pipeline` over a leading B; every argument (B, ...) or scalar.

    ``weights`` here is None or "propagated" (static)."""
    ip = jnp.asarray(image_points, jnp.float64)
    B, N = ip.shape[:2]
    bc = lambda x, s: jnp.broadcast_to(jnp.asarray(x, jnp.float64), (B,) + s)
    m = jnp.ones((B, N), bool) if mask is None else jnp.broadcast_to(jnp.asarray(mask, bool), (B, N))
    return _batched(weights, variant, bool(refine))(
        ip,
        bc(led_world, (N, 3)),
        m,
        bc(focal_px, ()),
        bc(roll, ()),
        bc(pitch, ()),
        bc(cx, ()),
        bc(cy, ()),
        bc(pixel_sigma, ()),
    )

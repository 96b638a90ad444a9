"""Minimal-set solvers and consensus sets: where more than two of a frame's LEDs are wrong.

Dropping one or two LEDs (:mod:`occjax.geometry.hypotheses`) cannot repair a frame with three or
more faulty LEDs (several moved map entries, reflections, wrong IDs). Here, as in RANSAC / MLESAC,
each *minimal set* of the frame's LEDs gives pose seeds in closed form:

- focal length known: 3 LEDs, :func:`p3p` (Grunert's quartic; up to 4 poses);
- focal length estimated: 4 LEDs, the planar homography with its focal length
  (:func:`occjax.geometry.pose_init.homography_init`; ceiling LEDs are coplanar, a non-coplanar
  set gets the best-fit plane's approximation).

At each seed every LED of the frame is tested with the same outlier model as the hypothesis
search: it belongs to the seed's *consensus set* when its Gaussian density, under its centre
covariance plus the seed's own uncertainty propagated to it (the minimal set fits its LEDs
exactly, so the prediction of the others is uncertain by ``J_i Sigma J_i^T`` with ``Sigma`` the
minimal set's pose covariance), is above the density of an outlier uniform over the image. The
MLESAC score of a seed is ``sum_i max(log N_i, log outlier)``.

Minimal sets are enumerated when there are at most :data:`MAX_ENUMERATED` (8 LEDs: C(8, 3) = 56,
C(8, 4) = 70), else drawn at random in rounds until the standard stopping rule
``k >= log(alpha) / log(1 - w^m)`` (w: the best consensus share so far, m the set size) says an
all-inlier set was drawn with probability 1 - alpha, at most :data:`MAX_SAMPLES` per frame.
The distinct consensus sets of each frame (best seed score first) are what the hypothesis search
refines with the full solver, checks and scores (kind ``consensus``).

Seeds are vision-only (no IMU, no focal prior): a faulty prior must not choose the LEDs.
"""

from __future__ import annotations

import functools
import math
from itertools import combinations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from occjax.geometry.check import Pose, fix_residuals, perturb
from occjax.geometry.padding import pad_axis0
from occjax.geometry.pose_init import homography_init

MAX_ENUMERATED = 70
"""Frames with at most this many minimal sets get all of them."""
MAX_SAMPLES = 1024
"""Most minimal sets drawn for one frame."""
ROUND = 64
"""Minimal sets drawn per frame and round (sampling)."""
MAX_SETS_PER_FRAME = 8
"""Distinct consensus sets kept per frame (highest seed score first) for the full solver."""
SEED_CHUNK = 128
"""Seeds evaluated per compiled call (padded)."""

# ---------------------------------------------------------------- P3P


def _cbrt(z):
    """Principal complex cube root (0 at 0)."""
    r = jnp.abs(z)
    return jnp.where(r > 0, jnp.exp(jnp.log(jnp.where(r > 0, z, 1.0)) / 3.0), 0.0)


def quartic_roots(k):
    """The 4 complex roots of ``k[0] x^4 + k[1] x^3 + k[2] x^2 + k[3] x + k[4]`` (Ferrari, k[0] != 0).

    Depressed quartic ``y^4 + p y^2 + q y + r`` (x = y - b / 4), resolvent cubic
    ``8 m^3 + 8 p m^2 + (2 p^2 - 8 r) m - q^2 = 0`` (Cardano; the root of largest modulus), then
    ``(y^2 + p/2 + m)^2 = 2 m (y - q / 4m)^2``: two quadratics."""
    k = jnp.asarray(k, jnp.complex128)
    b, c, d, e = k[1] / k[0], k[2] / k[0], k[3] / k[0], k[4] / k[0]
    p = c - 3 * b**2 / 8
    q = d - b * c / 2 + b**3 / 8
    r = e - b * d / 4 + b**2 * c / 16 - 3 * b**4 / 256
    a2, a1, a0 = p, p**2 / 4 - r, -(q**2) / 8  # m^3 + a2 m^2 + a1 m + a0
    P = a1 - a2**2 / 3
    Q = 2 * a2**3 / 27 - a2 * a1 / 3 + a0
    u = _cbrt(-Q / 2 + jnp.sqrt(Q**2 / 4 + P**3 / 27))
    w = jnp.exp(2j * jnp.pi / 3 * jnp.arange(3))
    uw = u * w
    t = uw - jnp.where(jnp.abs(uw) > 0, P / (3 * jnp.where(jnp.abs(uw) > 0, uw, 1.0)), 0.0)
    m3 = t - a2 / 3
    m = m3[jnp.argmax(jnp.abs(m3))]
    s = jnp.sqrt(2 * m)
    qs = jnp.where(jnp.abs(s) > 0, q / (2 * jnp.where(jnp.abs(s) > 0, s, 1.0)), 0.0)
    c_plus, c_minus = p / 2 + m + qs, p / 2 + m - qs  # y^2 - s y + c_plus, y^2 + s y + c_minus
    d_plus, d_minus = jnp.sqrt(s**2 - 4 * c_plus), jnp.sqrt(s**2 - 4 * c_minus)
    y = jnp.stack([(s + d_plus) / 2, (s - d_plus) / 2, (-s + d_minus) / 2, (-s - d_minus) / 2])
    return y - b / 4


def _kabsch(X, P):
    """R_cw (3, 3), C (3,) with X_i = R_cw (P_i - C) as nearly as possible (X, P (n, 3))."""
    Xm, Pm = jnp.mean(X, 0), jnp.mean(P, 0)
    Hm = (X - Xm).T @ (P - Pm)
    U, _, Vt = jnp.linalg.svd(Hm)
    d = jnp.sign(jnp.linalg.det(U @ Vt))
    R = U @ jnp.diag(jnp.array([1.0, 1.0, 0.0]) + jnp.array([0.0, 0.0, 1.0]) * d) @ Vt
    return R, Pm - R.T @ Xm


def p3p(bearings, world):
    """Camera poses seeing 3 world points along 3 bearings (Grunert, as reviewed by Haralick 1994).

    bearings (3, 3): unit camera-frame directions to the points; world (3, 3) m. With distances
    ``s_1``, ``s_2 = u s_1``, ``s_3 = v s_1`` the law of cosines for the three pairs gives two
    quadratics in u; their resultant is a quartic in v (coefficients derived symbolically, B = |P1 -
    P3|^2 normalised to 1). Each real root v (polished by Newton steps) gives u from the pair
    (P1, P2) (the root of its quadratic that fits (P2, P3)), then the distances and the pose by
    Kabsch. Returns (R_cw (4, 3, 3), C (4, 3) m, valid (4,) bool: a real root with positive
    distances that reprojects the three points)."""
    b1, b2, b3 = bearings
    c12, c13, c23 = b1 @ b2, b1 @ b3, b2 @ b3
    A = jnp.sum((world[0] - world[1]) ** 2)
    B = jnp.sum((world[0] - world[2]) ** 2)
    Cd = jnp.sum((world[1] - world[2]) ** 2)
    a, c = A / B, Cd / B
    k4 = -(-(a**2) + 4 * a * c23**2 - 2 * a + 2 * a * c - 1 + 2 * c - c**2)
    k3 = 4 * (
        -(a**2) * c13 + a * c12 * c23 + 2 * a * c13 * c23**2 - a * c13 + 2 * a * c * c13
        - c12 * c23 + c * c12 * c23 + c * c13 - c**2 * c13
    )  # fmt: skip
    k2 = 2 * (
        2 * a**2 * c13**2 + a**2 - 4 * a * c12 * c13 * c23 - 2 * a * c23**2 - 4 * a * c * c13**2 - 2 * a * c
        + 2 * c12**2 + 2 * c23**2 - 1 - 2 * c * c12**2 - 4 * c * c12 * c13 * c23 + 2 * c**2 * c13**2 + c**2
    )  # fmt: skip
    k1 = 4 * (
        -(a**2) * c13 + a * c12 * c23 + a * c13 + 2 * a * c * c13 - c12 * c23
        + 2 * c * c12**2 * c13 + c * c12 * c23 - c * c13 - c**2 * c13
    )  # fmt: skip
    k0 = -(-(a**2) + 2 * a + 2 * a * c - 1 + 4 * c * c12**2 - 2 * c - c**2)
    coef = jnp.stack([k4, k3, k2, k1, k0])
    roots = quartic_roots(coef)
    v = jnp.real(roots)
    real = jnp.abs(jnp.imag(roots)) <= 1e-3 * (1.0 + jnp.abs(v))

    def newton(v, _):
        f = jnp.polyval(coef, v)
        df = jnp.polyval(coef[:-1] * jnp.arange(4, 0, -1), v)
        step = jnp.where(jnp.abs(df) > 1e-300, f / jnp.where(jnp.abs(df) > 1e-300, df, 1.0), 0.0)
        return v - step, None

    v, _ = jax.lax.scan(newton, v, None, length=4)
    q13 = 1 + v**2 - 2 * v * c13  # s1^2 q13 = B
    disc = c12**2 - 1 + a * q13  # u^2 - 2 c12 u + 1 - a q13 = 0
    sq = jnp.sqrt(jnp.maximum(disc, 0.0))
    us = jnp.stack([c12 + sq, c12 - sq], -1)  # (4, 2)
    e2 = jnp.abs(us**2 + v[:, None] ** 2 - 2 * us * v[:, None] * c23 - c * q13[:, None])
    u = jnp.where(e2[:, 0] <= e2[:, 1], us[:, 0], us[:, 1])
    s1 = jnp.sqrt(B / jnp.where(q13 > 0, q13, 1.0))
    s = jnp.stack([s1, u * s1, v * s1], -1)  # (4, 3)
    X = s[:, :, None] * bearings[None]  # (4, 3, 3) camera frame
    R, C = jax.vmap(_kabsch, in_axes=(0, None))(X, world)
    Xr = jnp.einsum("kij,knj->kni", R, world[None] - C[:, None])
    fit = jnp.max(jnp.linalg.norm(Xr - X, axis=-1), -1) <= 1e-6 * jnp.sqrt(jnp.maximum(A, B))
    ok = real & (q13 > 0) & (disc >= -1e-9) & jnp.all(s > 0, -1) & fit
    ok = ok & jnp.all(jnp.isfinite(R), (-2, -1)) & jnp.all(jnp.isfinite(C), -1)
    return R, C, ok


def bearings_of(uv, focal_px, cx, cy):
    """Unit camera-frame directions (..., 3) of pixels uv (..., 2) (pinhole, fx = fy)."""
    xy = (uv - jnp.stack([cx, cy], -1)[..., None, :]) / focal_px[..., None, None]
    b = jnp.concatenate([xy, jnp.ones_like(xy[..., :1])], -1)
    return b / jnp.linalg.norm(b, axis=-1, keepdims=True)


# ---------------------------------------------------------------- consensus at a seed


def consensus(pose: Pose, obs, sample, estimate_focal: bool, log_outlier):
    """Consensus set (N,) bool and MLESAC score () of a seed ``pose`` from the minimal set ``sample``
    (N,) bool of ``obs`` (its priors are ignored). An LED is in when its Gaussian log-density under
    ``cov_i + J_i Sigma J_i^T`` exceeds ``log_outlier`` (Sigma: the pose covariance of the sample's
    LEDs alone); the sample always is."""
    inf = jnp.full_like(obs.imu_sigma_rad, jnp.inf)
    vision = eqx.tree_at(lambda o: (o.imu_sigma_rad, o.focal_sigma_px), obs, (inf, inf))
    k = 6 + int(estimate_focal)
    fn = lambda th: fix_residuals(perturb(pose, th, estimate_focal, False), vision)
    th0 = jnp.zeros(k)
    n = obs.mask.shape[0]
    r = fn(th0)[: 2 * n].reshape(n, 2)
    J = jax.jacfwd(fn)(th0)[: 2 * n].reshape(n, 2, k)
    Js = J * sample[:, None, None]
    Hs = jnp.einsum("nik,nil->kl", Js, Js)
    lam, V = jnp.linalg.eigh(Hs)
    keep = lam > lam[-1] * 1e-12
    Sigma = (V * jnp.where(keep, 1.0 / jnp.where(keep, lam, 1.0), 0.0)) @ V.T
    S = jnp.eye(2) + jnp.einsum("nik,kl,njl->nij", J, Sigma, J)
    quad = jnp.einsum("ni,ni->n", r, jnp.linalg.solve(S, r[..., None])[..., 0])
    _, logdet_S = jnp.linalg.slogdet(S)
    cov = obs.cov_px
    logdet_cov = jnp.log(cov[:, 0, 0] * cov[:, 1, 1] - cov[:, 0, 1] * cov[:, 1, 0])
    ll = -0.5 * quad - jnp.log(2 * jnp.pi) - 0.5 * (logdet_S + logdet_cov)
    ll = jnp.where(jnp.isfinite(ll), ll, -jnp.inf)
    inlier = obs.mask & ((ll > log_outlier) | sample)
    score = jnp.sum(jnp.where(obs.mask, jnp.maximum(ll, log_outlier), 0.0))
    return inlier, score


@functools.partial(jax.jit, static_argnames=("estimate_focal",))
def _seed_consensus(obs, sample, focal_px, cx, cy, log_outlier, estimate_focal: bool):
    """Seeds of B minimal sets (obs with leading B, sample (B, N) bool) and their consensus:
    (inliers (B, S, N), score (B, S), valid (B, S)) with S = 4 (P3P) or 1 (homography)."""

    def one(o, smp, f, x0, y0):
        if estimate_focal:
            R, C, f1, ok = homography_init(o.uv_px, o.leds_m, smp, f, x0, y0, True)
            R, C, f1, ok = R[None], C[None], f1[None], ok[None]
        else:
            idx = jnp.argsort(~smp, stable=True)[:3]
            b = bearings_of(o.uv_px[idx], f, x0, y0)
            R, C, ok = p3p(b, o.leds_m[idx])
            f1 = jnp.full(4, f)
        R = jnp.where(ok[:, None, None], R, jnp.eye(3))
        C = jnp.where(ok[:, None], C, 0.0)
        Xc = jnp.einsum("kij,knj->kni", R, o.leds_m[None] - C[:, None])
        front = jnp.all(jnp.where(smp[None], Xc[..., 2] > 0, True), -1)
        pose = Pose(R, C, f1, jnp.full(R.shape[0], x0), jnp.full(R.shape[0], y0))
        inl, score = jax.vmap(lambda p: consensus(p, o, smp, estimate_focal, log_outlier))(pose)
        ok = ok & front & jnp.isfinite(score)
        return inl & ok[:, None], jnp.where(ok, score, -jnp.inf), ok

    return jax.vmap(one)(obs, sample, focal_px, cx, cy)


# ---------------------------------------------------------------- minimal sets of many frames


def _evaluate(obs, rows, samples, focal_px, cx, cy, log_outlier, estimate_focal):
    """Seeds of minimal sets ``samples`` (K, N) bool of frames ``rows`` (K,) of ``obs`` (F, ...):
    (inliers (K, S, N), score (K, S)), evaluated in padded chunks of SEED_CHUNK."""
    K = len(rows)
    inl, sc = [], []
    for s in range(0, K, SEED_CHUNK):
        e = min(K, s + SEED_CHUNK)
        r = pad_axis0(rows[s:e], SEED_CHUNK, rows[0])
        o = jax.tree_util.tree_map(lambda a, r=r: np.asarray(a)[r], obs)
        smp = pad_axis0(samples[s:e], SEED_CHUNK, False)
        smp[e - s :] = samples[0]
        i, c, _ = _seed_consensus(o, smp, focal_px[r], cx[r], cy[r], log_outlier, estimate_focal)
        inl.append(np.asarray(i)[: e - s])
        sc.append(np.asarray(c)[: e - s])
    return np.concatenate(inl), np.concatenate(sc)


def _subsets(n: int, m: int, rng, count: int | None):
    """(K, m) index sets into range(n): all of them (count None), else ``count`` random ones."""
    if count is None:
        return np.array(list(combinations(range(n), m)), int).reshape(-1, m)
    return np.argsort(rng.random((count, n)), 1)[:, :m]


MIN_SHAPE = 0.05
"""Least ``2 area / longest side^2`` of every triangle of a minimal set (~3 deg at its sharpest
corner): three nearly collinear LEDs leave P3P and the homography without a unique solution."""


def well_posed(points) -> np.ndarray:
    """(K,) bool: no three of each minimal set's LEDs (points (K, m, 3) m) are nearly collinear."""
    points = np.asarray(points, float)
    tri = np.array(list(combinations(range(points.shape[1]), 3)), int)
    a, b, c = (points[:, tri[:, i]] for i in range(3))  # (K, T, 3)
    area2 = np.linalg.norm(np.cross(b - a, c - a), axis=-1)
    side2 = np.max(np.stack([np.sum((b - a) ** 2, -1), np.sum((c - a) ** 2, -1), np.sum((c - b) ** 2, -1)]), 0)
    return np.all(area2 > MIN_SHAPE * np.maximum(side2, 1e-300), 1)


def consensus_sets(obs, frames, focal_px, cx, cy, *, estimate_focal: bool, image_area_px2: float,
                   alpha: float = 1e-3, seed: int = 0):  # fmt: skip
    """Distinct consensus sets of the frames ``frames`` (indices into ``obs``, the observations of
    F frames from :func:`occjax.geometry.check.observations`; their priors are not used).

    focal_px, cx, cy (F,): the intrinsics (a known focal length, or the start of the estimated one).
    Returns (frame (K,) int, mask (K, N) bool, score (K,) the best seed's MLESAC score), at most
    :data:`MAX_SETS_PER_FRAME` per frame, best first. See the module docstring."""
    m = 4 if estimate_focal else 3
    N = np.shape(obs.mask)[1]
    log_outlier = -math.log(image_area_px2)
    mask = np.asarray(obs.mask)
    rng = np.random.default_rng(seed)
    focal_px, cx, cy = (np.broadcast_to(np.asarray(a, float), mask.shape[:1]) for a in (focal_px, cx, cy))
    frames = np.asarray(frames, int)
    n_valid = mask[frames].sum(1) if frames.size else np.zeros(0, int)
    slots = np.argsort(~mask, 1, kind="stable")  # valid slots first
    rows_all, masks_all, scores_all = [], [], []

    world = np.asarray(obs.leds_m)

    def run(fr, subsets):
        """Seeds of (frame, subset) pairs: fr (K,), subsets (K, m) positions among the valid slots;
        degenerate sets (:func:`well_posed`) are skipped (no seed, no consensus)."""
        idx = slots[fr[:, None], subsets]
        good = well_posed(world[fr[:, None], idx])
        fr, idx = fr[good], idx[good]
        if not fr.size:
            return np.zeros((0, 1, N), bool), np.full((0, 1), -np.inf), good
        smp = np.zeros((len(fr), N), bool)
        smp[np.arange(len(fr))[:, None], idx] = True
        inl, sc = _evaluate(obs, fr, smp, focal_px, cx, cy, log_outlier, estimate_focal)
        S = sc.shape[1]
        rows_all.append(np.repeat(fr, S))
        masks_all.append(inl.reshape(-1, N))
        scores_all.append(sc.reshape(-1))
        return inl, sc, good

    todo = frames[n_valid > m]  # a consensus set needs support beyond its minimal set
    nv = mask[todo].sum(1)
    enum = np.array([math.comb(int(n), m) <= MAX_ENUMERATED for n in nv], bool)
    for n in np.unique(nv[enum]):
        fr = todo[enum & (nv == n)]
        sub = _subsets(int(n), m, rng, None)
        run(np.repeat(fr, len(sub)), np.tile(sub, (len(fr), 1)))
    # sampling: rounds of ROUND sets per frame until the stopping rule or MAX_SAMPLES
    samp = todo[~enum]
    drawn = np.zeros(len(samp), int)
    best = np.full(len(samp), m + 0.0)
    while samp.size:
        need = np.array([_needed(b / n, m, alpha) for b, n in zip(best, mask[samp].sum(1), strict=True)], float)
        active = (drawn < need) & (drawn < MAX_SAMPLES)
        if not active.any():
            break
        fr_idx = np.flatnonzero(active)
        fr = np.repeat(samp[fr_idx], ROUND)
        sub = np.concatenate([_subsets(int(mask[f].sum()), m, rng, ROUND) for f in samp[fr_idx]])
        inl, sc, good = run(fr, sub)
        size = np.zeros(len(fr))
        size[good] = np.where(np.isfinite(sc), inl.sum(-1), 0).max(-1)
        best[fr_idx] = np.maximum(best[fr_idx], size.reshape(len(fr_idx), ROUND).max(1))
        drawn[fr_idx] += ROUND
    if not rows_all:
        return np.zeros(0, int), np.zeros((0, N), bool), np.zeros(0)
    rows, masks, scores = np.concatenate(rows_all), np.concatenate(masks_all), np.concatenate(scores_all)
    keep = np.isfinite(scores) & (masks.sum(1) > m)
    return _distinct(rows[keep], masks[keep], scores[keep])


def _needed(w: float, m: int, alpha: float) -> float:
    """Draws for an all-inlier minimal set with probability 1 - alpha at inlier share w."""
    p = min(max(w, 1e-9), 1.0) ** m
    return 0.0 if p >= 1.0 else math.log(alpha) / math.log1p(-p)


def _distinct(rows, masks, scores):
    """Per frame, its distinct masks with their best score, best first, at most MAX_SETS_PER_FRAME."""
    key = np.concatenate([rows[:, None], masks.astype(int)], 1)
    order = np.lexsort((-scores, rows))
    key, rows, masks, scores = key[order], rows[order], masks[order], scores[order]
    _, first = np.unique(key, axis=0, return_index=True)
    first = np.sort(first)
    rows, masks, scores = rows[first], masks[first], scores[first]
    order = np.lexsort((-scores, rows))
    rows, masks, scores = rows[order], masks[order], scores[order]
    rank = np.arange(len(rows)) - np.searchsorted(rows, rows)
    keep = rank < MAX_SETS_PER_FRAME
    return rows[keep], masks[keep], scores[keep]

"""Batched per-region measurement: edges -> circle fit -> band profile for all regions at once.

The K candidate crops of a frame are copied into one padded stack ``V`` (K, H, W) (outside each
region: its background level). Row edges (on the lines some region lights), the weighted
algebraic circle fit with one trimming round, and the band profiles (on the lines and columns
some interior reaches) are then NumPy/OpenCV operations over the whole stack, so the per-frame
cost does not grow with per-region Python overhead. Regions whose circle fit leaves many points unexplained
(an occluder, or a tilted camera's ellipse) are refitted one by one with the robust
:func:`occjax.decode.centre.fit_outline` (LMedS start, ellipse test).
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import cv2
import numpy as np

from . import covariance
from .centre import Outline, conic_of, fit_outline

VERT_SHRINK = 0.5  # px the interior loses at the first and last lines (see measure_batch)


def _weighted_circle(F, Wt):
    """Batched weighted algebraic (Kasa) circle fit. F: (K, M, 4) point features [x, y, 1, x^2 + y^2],
    Wt: (K, M) weights. Returns cx, cy, r, each (K, 1).

    Minimises sum w (x^2 + y^2 - P x - Q y - R)^2: one batched (K, 4, M) x (K, M, 4) product gives
    all the sums; the symmetric 3x3 normal equations (+1e-9 ridge) are solved by the adjugate, in
    plain floats per region (a dozen NumPy calls on (K,) arrays cost 4x more at these sizes).
    With edge points on both sides of (nearly) every bright row the Kasa bias, O(sigma^2 / r), is
    below 0.01 px for sigma ~ 0.3 px; partial arcs (occlusion) go to the geometric fit instead.
    """
    N = np.matmul(F.transpose(0, 2, 1) * Wt[:, None, :], F)[:, :3]  # (K, 3, 4)
    out = []
    for (a, b, c, r0), (_, d, e, r1), (_, _, f, r2) in N.tolist():
        a, d, f = a + 1e-9, d + 1e-9, f + 1e-9
        c00, c01, c02 = d * f - e * e, c * e - b * f, b * e - c * d
        c11, c12, c22 = a * f - c * c, b * c - a * e, a * d - b * b
        det = a * c00 + b * c01 + c * c02
        det = det if det != 0 else 1e-300
        cx = (c00 * r0 + c01 * r1 + c02 * r2) / (2 * det)
        cy = (c01 * r0 + c11 * r1 + c12 * r2) / (2 * det)
        s2 = (c02 * r0 + c12 * r1 + c22 * r2) / det
        out.append((cx, cy, math.sqrt(max(s2 + cx * cx + cy * cy, 1e-12)) if math.isfinite(s2) else math.nan))
    p = np.array(out).reshape(-1, 3, 1)
    return p[:, 0], p[:, 1], p[:, 2]


def _masked_median(A, valid):
    """Median of A over valid entries per row: (K, M) -> (K,) (inf-padded sort)."""
    S = np.sort(np.where(valid, A, np.inf), axis=1)
    n = valid.sum(1)
    idx = np.minimum(np.maximum((n - 1) // 2, 0), A.shape[1] - 1)
    return np.where(n > 0, S[np.arange(len(A)), idx], np.inf)


def _scaled_stack(raw, M, scale, bg):
    """float32 ``raw * scale`` where M, else ``bg``: (K, H, W). 8-bit frames through a 256-entry table."""
    if raw.dtype == np.uint8:
        K, H, W = raw.shape
        lut = (np.arange(256, dtype=np.float32) * np.float32(scale)).reshape(1, 256)
        V = cv2.LUT(raw.reshape(K * H, W), lut).reshape(K, H, W)
        np.copyto(V, np.float32(bg), where=~M)
        return V
    return np.where(M, np.multiply(raw, np.float32(scale), dtype=np.float32), np.float32(bg))


EDGE_FRACTION = 0.5  # a line's edges: where it crosses this fraction of its own level
RIM_EDGE_FRACTION = 0.2  # ... for discs whose half-level contour is not their rim (see measure_batch)


def _edge_points(V, e0, e1, level, lit, amp, bg, frac, index=False, own_width=None):
    """Left and right edge of every line e0..e1 of every region at ``bg + frac * level``, sub-pixel
    (linear interpolation), as circle-fit features [x, y, 1, x^2 + y^2] (K, 2 He, 4), left edges
    then right, and weights (K, 2 He): the line's level / amp, 0 where the line is unlit or its
    edges are not both inside the crop. own_width: (K,) the width of each region's own frame's
    stack (:func:`measure_crops`), which a line without light takes as its right "edge" there."""
    K, H, Wd = V.shape
    He = e1 - e0
    thr = bg + frac * level
    above = V[:, e0:e1] > np.where(lit, thr, np.inf)[..., None]  # unlit lines: nothing above
    left = np.argmax(above, axis=2)
    right = Wd - 1 - np.argmax(above[..., ::-1], axis=2)
    if own_width is not None:  # (a line without light: its own stack's last column, as there)
        right = np.where(above.any(axis=2), right, own_width[:, None] - 1)
    ok = (left > 0) & (right < Wd - 1) & (right - left >= 1) & (amp[:, None] > 0)
    # the four samples around both edges of every line: one gather from the flat stack (on lines
    # that are not ok the indices may reach the neighbouring line: finite values, weight 0)
    line0 = (np.arange(0, K * H, H)[:, None] + np.arange(e0, e1)) * Wd
    lf, rf = left + line0, right + line0
    a0, a1, b0, b1 = np.take(V, np.concatenate([lf - 1, lf, rf, rf + 1]), mode="clip").reshape(4, K, He)
    xl = (left - 1) + np.minimum(np.maximum((thr - a0) / np.maximum(a1 - a0, 1e-12), 0.0), 1.0)
    xr = right + np.minimum(np.maximum((b0 - thr) / np.maximum(b0 - b1, 1e-12), 0.0), 1.0)
    wt = np.where(ok, np.minimum(np.maximum(level / np.maximum(amp[:, None], 1e-12), 0.0), 1.0), 0.0)
    lines = np.arange(e0, e1, dtype=np.float64)
    Fe = np.empty((K, 2 * He, 4))
    Fe[:, :He, 0], Fe[:, He:, 0] = xl, xr
    Fe[:, :He, 1], Fe[:, He:, 1] = lines, lines
    Fe[..., 2] = 1.0
    X, Y = Fe[..., 0], Fe[..., 1]
    Fe[..., 3] = X * X + Y * Y
    if index:  # (also the first pixels above the level from either side, and the lines where both are)
        return Fe, np.concatenate([wt, wt], 1), (left, right, ok)
    return Fe, np.concatenate([wt, wt], 1)


_WIN = np.arange(-12, 13)  # pixels about a line's half-level edge searched for its 25 % / 75 % crossings


def _edge_sigma(V, e0, e1, level, lit, amp, bg, p, edges) -> np.ndarray:
    """(K,) lens blur (px, Gaussian sigma) of each region from its disc's edges along the lines:
    the median distance between the 25 % and 75 % crossings of the lines' own levels, on the lines
    within half a radius of the centre line (where the rim crosses them steeply; each distance
    times the cosine of the crossing angle), is 1.349 sigma for a blurred step (less the pixel's
    own 1/12 px^2). Along a line the bands do not vary, so this measures the blur independently of
    the modulation. The crossings are searched within 12 px of the half-level edges (``edges``:
    :func:`_edge_points`' left, right, ok). NaN without such lines."""
    K, H, Wd = V.shape
    left, right, ok = edges
    He = e1 - e0
    lines = np.arange(e0, e1, dtype=np.float64)
    s = (lines[None, :] - p[:, 1:2]) / np.maximum(p[:, 2:3], 1e-9)  # sine of the rim's angle to the lines
    use = ok & lit & (np.abs(s) <= 0.5)
    # only the lines used (the middle half of each disc's lines): both edges of each, (n, 2), the
    # left edge then the right, each searched from outside inwards (sign +1 / -1), and both
    # crossings (25 %, 75 %) in one comparison
    kq, lq = np.nonzero(use)
    n = kq.size
    if n == 0:
        return np.full(K, np.nan)
    line0 = ((kq * H + (lq + e0)) * Wd)[:, None, None]
    start = np.stack([left[kq, lq], right[kq, lq]], 1)[..., None]
    sign = np.array([1, -1])[None, :, None]
    x = np.clip(start + sign * _WIN, 0, Wd - 1)  # (n, 2, 25), outwards -> inwards
    v = np.take(V, line0 + x, mode="clip")
    lev = level[kq, lq][:, None]
    bg = bg[kq][:, None] if np.ndim(bg) else bg  # (the region's background: (K,) or one for all)
    thr = np.stack([bg + 0.25 * lev, bg + 0.75 * lev])  # (2, n, 1): the same for both edges
    thr = np.broadcast_to(thr, (2, n, 2))
    above = v > thr[..., None]
    j = np.argmax(above, axis=3)  # first sample above, from outside (0 also when none is)
    jj = np.maximum(j, 1)
    row = np.arange(0, n * 2 * _WIN.size, _WIN.size).reshape(n, 2)
    a0 = np.take(v, row + (jj - 1))
    a1 = np.take(v, row + jj)
    f = np.clip((thr - a0) / np.maximum(a1 - a0, 1e-12), 0.0, 1.0)
    xs = np.where(j > 0, jj - 1 + f, np.nan)  # (j > 0: some sample is above, and not the outermost)
    sq = s[kq, lq]
    cos = np.sqrt(np.maximum(1.0 - sq * sq, 0.0))[:, None]  # (the rim crosses the line obliquely)
    wq = (xs[1] - xs[0]) * cos
    gq = np.isfinite(wq) & (wq >= 0)
    # back to (K, 2 He) (left edges then right) for the per-region median
    w = np.full((K, 2 * He), np.inf)
    good = np.zeros((K, 2 * He), bool)
    w[kq, lq], w[kq, lq + He] = wq[:, 0], wq[:, 1]
    good[kq, lq], good[kq, lq + He] = gq[:, 0], gq[:, 1]
    med = _masked_median(np.where(good, w, np.inf), good)
    s2 = (med / 1.349) ** 2 - 1.0 / 12.0
    return np.where(np.isfinite(med), np.sqrt(np.maximum(s2, 0.0)), np.nan)


class _CircleFits(NamedTuple):
    """:func:`_trimmed_circle` of K regions: p (K, 3) cx, cy, r; rms, explained (K,); npts, nkeep (K,)."""

    p: np.ndarray
    rms: np.ndarray
    explained: np.ndarray
    npts: np.ndarray
    nkeep: np.ndarray
    good: np.ndarray

    def replace(self, idx, other: _CircleFits, sel) -> _CircleFits:
        """These fits with regions idx taken from other[sel]."""
        out = [a.copy() for a in self]
        for a, b in zip(out, other, strict=True):
            a[idx] = b[sel]
        return _CircleFits(*out)


def _trimmed_circle(Fe, Wt) -> _CircleFits:
    """Weighted circle fit of the edge points, one trimming round (points pulled inside by an
    occluder are trimmed harder than those outside)."""
    X, Y = Fe[..., 0], Fe[..., 1]
    valid = Wt > 0
    npts = valid.sum(1)
    pcx, pcy, pr = _weighted_circle(Fe, Wt)
    res = np.hypot(X - pcx, Y - pcy) - pr
    res0 = np.abs(res)
    explained = np.where(npts > 0, (valid & (res0 < 0.75)).sum(1) / np.maximum(npts, 1), 0.0)
    # one trimming round (residuals of the first fit reused)
    s = np.maximum(1.4826 * _masked_median(res0, valid), 0.15)[:, None]
    keep = valid & (res > -3 * s) & (res < 4 * s)
    if not np.array_equal(keep, valid):  # (often nothing is trimmed: then the refit is the fit)
        pcx, pcy, pr = _weighted_circle(Fe, Wt * keep)
        res = np.hypot(X - pcx, Y - pcy) - pr
    nkeep = keep.sum(1)
    rms = np.sqrt((res**2 * keep).sum(1) / np.maximum(nkeep, 1))
    p = np.concatenate([pcx, pcy, pr], 1)
    good = (npts >= 6) & np.isfinite(p).all(1) & (p[:, 2] > 0)
    return _CircleFits(p, rms, explained, npts, nkeep, good)


def measure_batch(gray, scale, boxes, masks, bg, kh, lit_fraction=0.35):
    """Measure K regions of one frame. gray: oriented native frame; boxes (K, 4); masks: list of
    (h, w) bool; bg: the frame's background level (gray units in [0, 1]).

    Returns :class:`Measurements` (:func:`measure_crops` of the boxes' crops).
    """
    crops = [gray[y0:y1, x0:x1] for x0, y0, x1, y1 in np.asarray(boxes).reshape(-1, 4).tolist()]
    y0 = np.asarray(boxes).reshape(-1, 4)[:, 1]
    return measure_crops(
        crops, masks, y0, np.full(len(crops), float(bg)), scale, gray.dtype, kh, lit_fraction=lit_fraction
    )


def stack_columns_step(width: int) -> int:
    """Every how many columns the band profiles sample a stack whose widest crop is ``width`` px
    (a line is uniform across the disc: <= ~128 samples per line lose nothing)."""
    return max(1, (width + 2) // 128)


def measure_crops(crops, masks, y0, bg, scale, dtype, kh, *, widths=None, heights=None, groups=None, lit_fraction=0.35):
    """Measure K regions given as crops, possibly of several frames (one stack, the same numbers
    as each frame's :func:`measure_batch` of them: every step is per region, the padding holds the
    region's background). crops: K (h, w) native-depth arrays of ``dtype`` (oriented); masks: K
    (h, w) bool; y0 (K,) each crop's first frame row; bg (K,) each region's frame background
    (gray units in [0, 1]); scale: gray units per native unit (one for the stack); widths,
    heights: (K,) the widest and tallest crop of the stack each region's frame measured alone
    puts it in (None: this stack's): the centre covariance's local-level samples stay within that
    width and its level slope ends at that height, and the band profile's column step is the
    width's :func:`stack_columns_step` (one for the stack: the caller stacks regions of one step).
    groups: (K,) the stack of its own frame each region is in (None: this one): a region whose
    own stack holds an ellipse has its centre covariance computed with the ellipses' design.

    Returns :class:`Measurements`.
    """
    K = len(crops)
    if K == 0:
        z = np.zeros((0, 1))
        return Measurements([], [], z, z, z, np.zeros(0, np.int64), np.zeros((0, 2, 2)), np.zeros(0))
    hs = [c.shape[0] for c in crops]
    H, Wd = max(hs), max(c.shape[1] for c in crops) + 2
    if widths is not None:  # (at least each region's own frame's stack)
        H, Wd = max(H, int(np.max(heights))), max(Wd, int(np.max(widths)) + 2)
    raw = np.zeros((K, H, Wd), dtype)
    M = np.zeros((K, H, Wd), bool)
    for k, c in enumerate(crops):
        h, w = c.shape
        raw[k, :h, :w] = c
        M[k, :h, :w] = masks[k]
    # bg as the frame's Python float acts in each operation: float32 with float32 stacks and
    # levels (NumPy's weak scalars), float64 with float64 sums
    bg64 = np.asarray(bg, np.float64).reshape(K)
    bg32 = bg64.astype(np.float32)
    # outside each region: the background level
    V = _scaled_stack(raw, M, scale, bg32[:, None, None])
    # --- row edges (all regions) ---
    # max over each line of the 3-pixel running mean (cv2.blur (3, 1), reflect-101 ends): the
    # stack's first and last columns are background, so the interior means suffice
    # (scaling by 1/3 after the max: rounding is monotonic, the same numbers)
    acc = V[..., :-2] + V[..., 1:-1]
    acc += V[..., 2:]
    rowmax = acc.max(axis=2) * np.float32(1 / 3)
    srt = np.sort(rowmax, axis=1)  # ascending: the i-th largest is at H - 1 - i
    kk = np.arange(K)
    amp = srt[kk, [H - 1 - min(int(0.1 * h), H - 1) for h in hs]] - bg32  # 90th percentile of the region's rows
    level = rowmax - bg32[:, None]
    lit = level > lit_fraction * amp[:, None]
    # edges only on the lines some region lights (the others have no edge points)
    lit_lines = np.flatnonzero(lit.any(axis=0))
    e0, e1 = (int(lit_lines[0]), int(lit_lines[-1]) + 1) if lit_lines.size else (0, H)
    own = None if widths is None else _own_stacks(widths, heights, groups)
    level, lit = level[:, e0:e1], lit[:, e0:e1]
    ow = None if own is None else own["width"]
    Fe, Wt, edges = _edge_points(V, e0, e1, level, lit, amp, bg32[:, None], EDGE_FRACTION, index=True, own_width=ow)
    fit = _trimmed_circle(Fe, Wt)
    # a disc brighter in the middle than at its rim (diffuser hot spot, dome) has half-level
    # contours that are not circles, and the bands decide which lines are measured: the circle
    # centre is then biased (up to ~3 px). Such regions fit badly; edges at a low fraction of each
    # line's level sit on the physical rim instead, and are kept where they fit clearly better.
    cand = np.flatnonzero(fit.good & (fit.rms > 0.15) & (fit.npts >= 30))
    if cand.size:
        Fe2, Wt2 = _edge_points(
            V[cand], e0, e1, level[cand], lit[cand], amp[cand], bg32[cand, None], RIM_EDGE_FRACTION,
            own_width=None if ow is None else ow[cand],
        )  # fmt: skip
        fit2 = _trimmed_circle(Fe2, Wt2)
        # ... and where the rim is not far outside the half-level contour (<= 1.3x: measured
        # 1.03-1.22 on dome/gaussian discs); a larger jump is a dim blob's tail around an LED
        better = fit2.good & (fit2.rms < 0.6 * fit.rms[cand]) & (fit2.p[:, 2] <= 1.3 * fit.p[cand, 2])
        if better.any():
            Fe[cand[better]], Wt[cand[better]] = Fe2[better], Wt2[better]
            fit = fit.replace(cand[better], fit2, better)
    blur = _edge_sigma(V, e0, e1, level, lit, amp, bg32, fit.p, edges)
    X, Y = Fe[..., 0], Fe[..., 1]
    valid = Wt > 0
    outlines = []
    robust = (fit.explained < 0.9) | ((fit.rms > 0.3) & (fit.npts >= 30))
    pl, rmsl, nkl, gl, rl = fit.p.tolist(), fit.rms.tolist(), fit.nkeep.tolist(), fit.good.tolist(), robust.tolist()
    for k in range(K):
        if not gl[k]:
            outlines.append(None)
            continue
        if rl[k]:
            v = valid[k]
            outlines.append(fit_outline(X[k, v], Y[k, v], Wt[k, v]))
            continue
        cx, cy, r = pl[k]
        outlines.append(Outline(cx, cy, r, r, 0.0, rmsl[k], nkl[k], "circle"))
    lsb = scale if np.dtype(dtype).kind in "ui" else 0.0
    cov, shift = _covariance(V, bg64, Fe, Wt, outlines, rowmax - bg32[:, None], lsb, own)
    # the edges sit at a fraction of each line's maximum, inside the rim where the disc is dimmer
    # next to them (cos^4, emission angle, vignetting): the centre moved back by that bias
    for k in np.flatnonzero(np.any(shift != 0.0, axis=1)).tolist():
        o = outlines[k]
        outlines[k] = dataclasses.replace(o, cx=o.cx + float(shift[k, 0]), cy=o.cy + float(shift[k, 1]))
    # --- band profiles (all regions) ---
    # interior: the outline shrunk by the blurred rim. Along a line the rim is left out in full
    # (h_shrink); the first and last lines, which carry band information, lose only VERT_SHRINK
    A, B, C, D, E, F, hsh, use = np.array([_interior_conic(o) for o in outlines]).T[:, :, None]
    use = use > 0
    rows = np.arange(H, dtype=np.float64)
    bq = B * rows + D
    cq = C * rows * rows + E * rows + F
    disc = np.where(use, bq * bq - 4 * A * cq, -1.0)  # no interior where there is no usable outline
    sq = np.sqrt(np.maximum(disc, 0.0))
    xlo = np.ceil((-bq - sq) / (2 * A) + hsh)
    xhi = np.floor((-bq + sq) / (2 * A) - hsh)
    live = (disc > 0) & (xhi >= xlo)  # (K, H) lines with a non-empty interior
    n = np.zeros((K, H))
    ssum = np.zeros((K, H))
    # a line is uniform across the disc: averaging every cs-th pixel of it (<= ~128 per line)
    # loses nothing but sqrt(cs) of already negligible noise and saves the work on large LEDs
    cs = stack_columns_step(Wd - 2)
    any_line = live.any(axis=0)
    wc = 0
    if any_line.any():
        # the pixel work covers only the lines and columns some interior reaches (+ kh lines for the
        # band dilation); each region's slab gets kh dark lines below it, so that the dilation of
        # the stacked (K * lines, columns) image never reaches the next region's first lines
        lines = np.flatnonzero(any_line)
        r0, r1 = max(0, int(lines[0]) - kh), min(H, int(lines[-1]) + 1 + kh)
        j0 = max(0, int(math.ceil(xlo[live].min() / cs)))
        j1 = min(-(-Wd // cs), int(xhi[live].max()) // cs + 1)
        hc, wc = r1 - r0, j1 - j0
    if wc > 0:
        Vc = V[:, r0:r1, j0 * cs : j1 * cs : cs]
        bright = np.zeros((K, hc + kh, wc), bool)
        np.greater(Vc - bg32[:, None, None], 0.25 * amp[:, None, None], out=bright[:, :hc])
        # bool is one byte 0/1: OpenCV dilates it as uint8 without a conversion either way
        dil = cv2.dilate(bright.view(np.uint8).reshape(K * (hc + kh), wc), np.ones((kh, 1), np.uint8))
        dil = dil.view(bool).reshape(K, hc + kh, wc)[:, :hc] & M[:, r0:r1, j0 * cs : j1 * cs : cs]
        # integer-valued bounds and columns: float32 compares are exact and half the memory traffic
        xx = np.arange(j0 * cs, j1 * cs, cs, dtype=np.float32)
        lo32 = np.where(live, xlo, np.inf)[:, r0:r1, None].astype(np.float32)
        inside = (xx >= lo32) & (xx <= xhi[:, r0:r1, None].astype(np.float32)) & dil
        # per-line pixel count and sum (the products V * inside are exact; sums in float64)
        cnt_c = cv2.reduce(inside.view(np.uint8).reshape(K * hc, wc), 1, cv2.REDUCE_SUM, dtype=cv2.CV_32S)
        n[:, r0:r1] = cnt_c.reshape(K, hc)
        sum_c = cv2.reduce((Vc * inside).reshape(K * hc, wc), 1, cv2.REDUCE_SUM, dtype=cv2.CV_64F)
        ssum[:, r0:r1] = sum_c.reshape(K, hc)
    prof = np.where(n > 0, (ssum / np.maximum(n, 1) - bg64[:, None]) / np.maximum(amp[:, None], 1e-12), 0.0)
    # compact each region's measured lines to the front (in row order), zero padding after them
    sel = n > 0
    cnt = np.count_nonzero(sel, axis=1)
    L = max(int(cnt.max()), 1)
    order = np.argsort(~sel, axis=1, kind="stable")[:, :L]  # (K, L) crop rows
    pad = np.arange(L) >= cnt[:, None]
    flat = order + np.arange(0, K * H, H)[:, None]
    y0 = np.asarray(y0).reshape(K, 1).astype(np.float64)
    return Measurements(
        outlines,
        amp.tolist(),
        np.where(pad, 0.0, order + y0),
        np.where(pad, 0.0, prof.reshape(-1)[flat]),
        np.where(pad, 0.0, n.reshape(-1)[flat]),
        cnt,
        cov,
        blur,
    )


def _own_stacks(widths, heights, groups) -> dict:
    """What :func:`measure_crops` needs of each region's own frame's stack: its width (crop width
    + 2) and height, and its ellipse group, each (K,)."""
    return {
        "width": np.asarray(widths, np.int64) + 2,
        "height": np.asarray(heights, np.int64),
        "groups": np.asarray(groups),
    }


def _covariance(V, bg, Fe, Wt, outlines, level, lsb, own):
    """:func:`occjax.decode.covariance.centre_covariance` of a stack of regions of several frames
    (``own``: :func:`_own_stacks`; None: one frame's stack), each region's as its own frame's stack
    gives it: the regions whose own stack holds an ellipse and the others in two calls."""
    if own is None:
        return covariance.centre_covariance(V, bg, Fe, Wt, outlines, level, lsb)
    kw = {"stack_width": own["width"], "stack_height": own["height"]}
    ell = np.array([o is not None and o.kind == "ellipse" for o in outlines])
    gen = np.zeros(len(outlines), bool)
    if ell.any():
        gen = np.isin(own["groups"], own["groups"][ell])
    if gen.all() or not gen.any():
        return covariance.centre_covariance(V, bg, Fe, Wt, outlines, level, lsb, **kw)
    cov, shift = np.empty((len(outlines), 2, 2)), np.empty((len(outlines), 2))
    for sel, general in ((np.flatnonzero(gen), True), (np.flatnonzero(~gen), False)):
        cov[sel], shift[sel] = covariance.centre_covariance(
            V[sel], bg[sel], Fe[sel], Wt[sel], [outlines[i] for i in sel], level[sel], lsb, general=general,
            **{k: v[sel] for k, v in kw.items()},
        )  # fmt: skip
    return cov, shift


class Measurements(NamedTuple):
    """:func:`measure_batch` of K regions. outlines: K entries, None where no outline was found
    (crop pixels); amp: K disc levels (gray units above the background); rows, profile, weight:
    (K, L) band profiles (frame rows, profile in units of amp, pixels per line), each region's
    n_rows[k] lines first, zero after them; center_cov: (K, 2, 2) covariance of each outline
    centre (px^2, :func:`occjax.decode.covariance.centre_covariance`)."""

    outlines: list
    amp: list
    rows: np.ndarray
    profile: np.ndarray
    weight: np.ndarray
    n_rows: np.ndarray
    center_cov: np.ndarray
    edge_sigma: np.ndarray | None = None  # (K,) lens blur from the disc's edges along the lines (px)


def _interior_conic(o: Outline | None) -> tuple:
    """Conic (A..F) of the outline shrunk by VERT_SHRINK px, the further shrink along a line
    (h_shrink, px) and whether there is an interior (1.0 / 0.0); plain floats (one region)."""
    if o is None:
        return (1.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0)
    rad = math.sqrt(o.a * o.b)
    shrink = min(1.0 + 0.1 * rad, 0.3 * rad)
    sv = min(VERT_SHRINK, shrink)
    a, b = o.a - sv, o.b - sv
    if not b > 0.5:
        return (1.0, 0.0, 1.0, 0.0, 0.0, 1.0, shrink - sv, 0.0)
    return (*conic_of(o.cx, o.cy, a, b, o.angle_rad).tolist(), shrink - sv, 1.0)


def kernel_rows(dark_band_rows: float) -> int:
    return int(math.ceil(dark_band_rows)) + 2

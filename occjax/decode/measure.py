"""Batched per-region measurement: edges -> circle fit -> band profile for all regions at once.

The K candidate crops of a frame are copied into one padded stack ``V`` (K, H, W) (outside each
region: its background level; ``kh`` spare rows at the bottom so operations along the readout
axis never reach the next crop when the stack is viewed as one (K*H, W) image for OpenCV). Row
edges, the weighted algebraic circle fit with one trimming round, and
the band profiles are then NumPy operations over the whole stack, so the per-frame cost does not
grow with per-region Python overhead. Regions whose circle fit leaves many points unexplained
(an occluder, or a tilted camera's ellipse) are refitted one by one with the robust
:func:`occjax.decode.centre.fit_outline` (LMedS start, ellipse test).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from .centre import Outline, fit_outline

VERT_SHRINK = 0.5  # px the interior loses at the first and last lines (see measure_batch)


def _weighted_circle(X, Y, Wt):
    """Batched weighted algebraic (Kasa) circle fit. X, Y, Wt: (K, M). Returns (K, 3) cx, cy, r.

    With edge points on both sides of (nearly) every bright row the Kasa bias, O(sigma^2 / r), is
    below 0.01 px for sigma ~ 0.3 px; partial arcs (occlusion) go to the geometric fit instead.
    """
    WX, WY = Wt * X, Wt * Y
    Z = X * X + Y * Y
    sw, sx, sy = Wt.sum(1), WX.sum(1), WY.sum(1)
    sxx, sxy, syy = (WX * X).sum(1), (WX * Y).sum(1), (WY * Y).sum(1)
    # symmetric 3x3 normal equations (+1e-9 ridge) solved by the adjugate: no batched LAPACK call
    a, b, c = sxx + 1e-9, sxy, sx
    d, e, f = syy + 1e-9, sy, sw + 1e-9
    r0, r1, r2 = (WX * Z).sum(1), (WY * Z).sum(1), (Wt * Z).sum(1)
    c00, c01, c02 = d * f - e * e, c * e - b * f, b * e - c * d
    c11, c12, c22 = a * f - c * c, b * c - a * e, a * d - b * b
    det = a * c00 + b * c01 + c * c02
    det = np.where(det != 0, det, 1e-300)
    cx = (c00 * r0 + c01 * r1 + c02 * r2) / (2 * det)
    cy = (c01 * r0 + c11 * r1 + c12 * r2) / (2 * det)
    s2 = (c02 * r0 + c12 * r1 + c22 * r2) / det
    r = np.sqrt(np.maximum(s2 + cx * cx + cy * cy, 1e-12))
    return np.stack([cx, cy, r], -1)


def _masked_median(A, valid):
    """Median of A over valid entries per row: (K, M) -> (K,) (inf-padded sort)."""
    S = np.sort(np.where(valid, A, np.inf), axis=1)
    n = valid.sum(1)
    idx = np.clip((n - 1) // 2, 0, A.shape[1] - 1)
    return np.where(n > 0, S[np.arange(len(A)), idx], np.inf)


def measure_batch(gray, scale, boxes, masks, bg, kh, lit_fraction=0.35):
    """Measure K regions. gray: oriented native frame; boxes (K, 4); masks: list of (h, w) bool.

    Returns a list of K entries: None (no outline) or dict(outline (crop px), x0, y0, amp,
    rows (L,) crop rows, profile (L,), weight (L,)).
    """
    K = len(boxes)
    if K == 0:
        return []
    hs = boxes[:, 3] - boxes[:, 1]
    ws = boxes[:, 2] - boxes[:, 0]
    H, Wd = int(hs.max()) + kh + 1, int(ws.max()) + 2
    raw = np.zeros((K, H, Wd), gray.dtype)
    M = np.zeros((K, H, Wd), bool)
    for k in range(K):
        x0, y0, x1, y1 = (int(v) for v in boxes[k])
        raw[k, : y1 - y0, : x1 - x0] = gray[y0:y1, x0:x1]
        M[k, : y1 - y0, : x1 - x0] = masks[k]
    # outside each region: the background level (one multiply and one select for the stack)
    V = np.where(M, np.multiply(raw, np.float32(scale), dtype=np.float32), np.float32(bg))
    # --- row edges (all regions) ---
    # max over each line of the 3-pixel running mean (cv2.blur (3, 1), reflect-101 ends): the
    # stack's first and last columns are background, so the interior means suffice
    # (scaling by 1/3 after the max: rounding is monotonic, the same numbers)
    rowmax = (V[..., :-2] + V[..., 1:-1] + V[..., 2:]).max(axis=2) * np.float32(1 / 3)
    srt = np.sort(rowmax, axis=1)  # ascending: the i-th largest is at H - 1 - i
    amp = (
        srt[np.arange(K), H - 1 - np.clip((0.1 * hs).astype(int), 0, H - 1)] - bg
    )  # 90th percentile of the region's rows
    level = rowmax - bg
    lit = level > lit_fraction * amp[:, None]
    thr = bg + 0.5 * level
    above = V > np.where(lit, thr, np.inf)[..., None]  # unlit rows: nothing above
    left = np.argmax(above, axis=2)
    right = Wd - 1 - np.argmax(above[..., ::-1], axis=2)
    ok = (left > 0) & (right < Wd - 1) & (right - left >= 1) & (amp[:, None] > 0)
    Lm, Rm = np.clip(left - 1, 0, Wd - 1), np.clip(right + 1, 0, Wd - 1)
    a0 = np.take_along_axis(V, Lm[..., None], 2)[..., 0]
    a1 = np.take_along_axis(V, left[..., None], 2)[..., 0]
    b0 = np.take_along_axis(V, right[..., None], 2)[..., 0]
    b1 = np.take_along_axis(V, Rm[..., None], 2)[..., 0]
    xl = (left - 1) + np.clip((thr - a0) / np.maximum(a1 - a0, 1e-12), 0.0, 1.0)
    xr = right + np.clip((b0 - thr) / np.maximum(b0 - b1, 1e-12), 0.0, 1.0)
    rows = np.broadcast_to(np.arange(H, dtype=np.float64), (K, H))
    wt = np.where(ok, np.clip(level / np.maximum(amp[:, None], 1e-12), 0.0, 1.0), 0.0)
    X = np.concatenate([xl, xr], 1).astype(np.float64)
    Y = np.concatenate([rows, rows], 1)
    Wt = np.concatenate([wt, wt], 1)
    valid = Wt > 0
    npts = valid.sum(1)
    # --- circle fit, one trimming round ---
    keep = valid
    p = _weighted_circle(X, Y, Wt)
    res = np.hypot(X - p[:, :1], Y - p[:, 1:2]) - p[:, 2:]
    res0 = np.abs(res)
    explained = np.where(npts > 0, (valid & (res0 < 0.75)).sum(1) / np.maximum(npts, 1), 0.0)
    # one trimming round (residuals of the first fit reused)
    s = np.maximum(1.4826 * _masked_median(res0, keep), 0.15)[:, None]
    keep = valid & (res > -3 * s) & (res < 4 * s)
    p = _weighted_circle(X, Y, Wt * keep)
    res = np.hypot(X - p[:, :1], Y - p[:, 1:2]) - p[:, 2:]
    rms = np.sqrt((res**2 * keep).sum(1) / np.maximum(keep.sum(1), 1))
    outlines = []
    good = (npts >= 6) & np.isfinite(p).all(1) & (p[:, 2] > 0)
    robust = (explained < 0.9) | ((rms > 0.3) & (npts >= 30))
    pr = np.where(good[:, None], p, 1.0)
    circ = conics_of(pr[:, 0], pr[:, 1], pr[:, 2], pr[:, 2], np.zeros(K))  # (K, 6)
    nkeep = keep.sum(1)
    pl, rmsl, nkl = p.tolist(), rms.tolist(), nkeep.tolist()
    for k in range(K):
        if not good[k]:
            outlines.append(None)
            continue
        if robust[k]:
            v = valid[k]
            outlines.append(fit_outline(X[k, v], Y[k, v], Wt[k, v]))
            continue
        cx, cy, r = pl[k]
        outlines.append(Outline(cx, cy, r, r, 0.0, rmsl[k], int(nkl[k]), "circle", circ[k]))
    # --- band profiles (all regions) ---
    # a line is uniform across the disc: averaging every cs-th pixel of it (<= ~128 per line)
    # loses nothing but sqrt(cs) of already negligible noise and saves the work on large LEDs
    cs = max(1, Wd // 128)
    if cs > 1:
        V, M = V[:, :, ::cs], M[:, :, ::cs]
        Wd = V.shape[2]
    bright = (V - bg) > 0.25 * amp[:, None, None]
    # bool is one byte 0/1: OpenCV dilates it as uint8 without a conversion either way
    dil = cv2.dilate(bright.view(np.uint8).reshape(K * H, Wd), np.ones((kh, 1), np.uint8))
    dil = dil.view(bool).reshape(K, H, Wd) & M
    # interior: the outline shrunk by the blurred rim. Along a line the rim is left out in full
    # (h_shrink); the first and last lines, which carry band information, lose only VERT_SHRINK
    has_o = np.array([o is not None for o in outlines])
    prm = np.array([(o.cx, o.cy, o.a, o.b, o.angle_rad) if o else (0.0, 0.0, 2.0, 2.0, 0.0) for o in outlines])
    ocx, ocy, oa, ob, oth = prm.T
    rad = np.sqrt(oa * ob)
    shrink = np.minimum(1.0 + 0.1 * rad, 0.3 * rad)
    sv = np.minimum(VERT_SHRINK, shrink)
    hsh = np.where(has_o, shrink - sv, 0.0)
    a_s, b_s = oa - sv, ob - sv
    use = has_o & (b_s > 0.5)
    cn = conics_of(ocx, ocy, np.where(use, a_s, 1.0), np.where(use, b_s, 1.0), oth)
    cn = np.where(use[:, None], cn, np.array([1.0, 0, 1.0, 0, 0, 1.0]))  # empty conic
    A, B, C, D, E, F = cn.T[:, :, None]
    yv = rows
    bq = B * yv + D
    cq = C * yv * yv + E * yv + F
    disc = bq * bq - 4 * A * cq
    sq = np.sqrt(np.maximum(disc, 0.0))
    xlo = np.ceil((-bq - sq) / (2 * A) + hsh[:, None])
    xhi = np.floor((-bq + sq) / (2 * A) - hsh[:, None])
    # integer-valued bounds and columns: float32 compares are exact and half the memory traffic
    xx = (np.arange(Wd, dtype=np.float32) * np.float32(cs))[None, None, :]
    lo32 = np.where(disc > 0, xlo, np.inf).astype(np.float32)[..., None]
    inside = (xx >= lo32) & (xx <= xhi.astype(np.float32)[..., None]) & dil
    n = np.count_nonzero(inside, axis=2).astype(np.float64)
    ssum = np.einsum("khw,khw->kh", V, inside, dtype=np.float64)
    prof = np.where(n > 0, (ssum / np.maximum(n, 1) - bg) / np.maximum(amp[:, None], 1e-12), 0.0)
    out = []
    for k in range(K):
        if outlines[k] is None:
            out.append(None)
            continue
        sel = n[k] > 0
        out.append(
            {
                "outline": outlines[k],
                "x0": int(boxes[k, 0]),
                "y0": int(boxes[k, 1]),
                "amp": float(amp[k]),
                "rows": np.nonzero(sel)[0].astype(np.float64),
                "profile": prof[k, sel],
                "weight": n[k, sel],
            }
        )
    return out


def conics_of(cx, cy, a, b, th):
    """Batched :func:`occjax.decode.centre.conic_of`: (K,) arrays -> (K, 6) A, B, C, D, E, F."""
    c, s_ = np.cos(th), np.sin(th)
    A = (c / a) ** 2 + (s_ / b) ** 2
    B = 2 * c * s_ * (1 / a**2 - 1 / b**2)
    C = (s_ / a) ** 2 + (c / b) ** 2
    return np.stack(
        [A, B, C, -2 * A * cx - B * cy, -B * cx - 2 * C * cy, A * cx * cx + B * cx * cy + C * cy * cy - 1], 1
    )


def kernel_rows(dark_band_rows: float) -> int:
    return int(math.ceil(dark_band_rows)) + 2

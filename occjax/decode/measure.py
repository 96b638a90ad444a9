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

from .centre import Outline, conic_of, fit_outline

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
    N = np.stack([sxx, sxy, sx, sxy, syy, sy, sx, sy, sw], -1).reshape(-1, 3, 3)
    rhs = np.stack([(WX * Z).sum(1), (WY * Z).sum(1), (Wt * Z).sum(1)], -1)
    sol = np.linalg.solve(N + 1e-9 * np.eye(3), rhs[..., None])[..., 0]
    cx, cy = sol[:, 0] / 2, sol[:, 1] / 2
    r = np.sqrt(np.maximum(sol[:, 2] + cx * cx + cy * cy, 1e-12))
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
    V = np.empty((K, H, Wd), np.float32)
    V[:] = np.float32(bg)
    M = np.zeros((K, H, Wd), bool)
    sc = np.float32(scale)
    for k in range(K):
        x0, y0, x1, y1 = (int(v) for v in boxes[k])
        crop = gray[y0:y1, x0:x1].astype(np.float32) * sc
        m = masks[k]
        V[k, : y1 - y0, : x1 - x0] = np.where(m, crop, np.float32(bg))
        M[k, : y1 - y0, : x1 - x0] = m
    # --- row edges (all regions) ---
    sm = cv2.blur(V.reshape(K * H, Wd), (3, 1)).reshape(K, H, Wd)
    rowmax = sm.max(axis=2)
    srt = -np.sort(-rowmax, axis=1)
    amp = srt[np.arange(K), np.clip((0.1 * hs).astype(int), 0, H - 1)] - bg  # 90th percentile of the region's rows
    level = rowmax - bg
    lit = level > lit_fraction * amp[:, None]
    thr = bg + 0.5 * level
    above = (V > thr[..., None]) & lit[..., None]
    has = above.any(axis=2)
    left = np.argmax(above, axis=2)
    right = Wd - 1 - np.argmax(above[..., ::-1], axis=2)
    ok = has & (left > 0) & (right < Wd - 1) & (right - left >= 1) & (amp[:, None] > 0)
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
    res0 = np.abs(np.hypot(X - p[:, :1], Y - p[:, 1:2]) - p[:, 2:])
    explained = np.where(npts > 0, (valid & (res0 < 0.75)).sum(1) / np.maximum(npts, 1), 0.0)
    for _ in range(1):
        res = np.hypot(X - p[:, :1], Y - p[:, 1:2]) - p[:, 2:]
        s = np.maximum(1.4826 * _masked_median(np.abs(res), keep), 0.15)[:, None]
        keep = valid & (res > -3 * s) & (res < 4 * s)
        p = _weighted_circle(X, Y, Wt * keep)
    res = np.hypot(X - p[:, :1], Y - p[:, 1:2]) - p[:, 2:]
    rms = np.sqrt((res**2 * keep).sum(1) / np.maximum(keep.sum(1), 1))
    outlines = []
    for k in range(K):
        if npts[k] < 6 or not np.all(np.isfinite(p[k])) or p[k, 2] <= 0:
            outlines.append(None)
            continue
        if explained[k] < 0.9 or (rms[k] > 0.3 and npts[k] >= 30):
            v = valid[k]
            outlines.append(fit_outline(X[k, v], Y[k, v], Wt[k, v]))
            continue
        cx, cy, r = (float(t) for t in p[k])
        outlines.append(
            Outline(cx, cy, r, r, 0.0, float(rms[k]), int(keep[k].sum()), "circle", conic_of(cx, cy, r, r, 0.0))
        )
    # --- band profiles (all regions) ---
    # a line is uniform across the disc: averaging every cs-th pixel of it (<= ~128 per line)
    # loses nothing but sqrt(cs) of already negligible noise and saves the work on large LEDs
    cs = max(1, Wd // 128)
    if cs > 1:
        V, M = V[:, :, ::cs], M[:, :, ::cs]
        Wd = V.shape[2]
    bright = ((V - bg) > 0.25 * amp[:, None, None]).astype(np.uint8)
    dil = (cv2.dilate(bright.reshape(K * H, Wd), np.ones((kh, 1), np.uint8)).reshape(K, H, Wd) > 0) & M
    cxs = np.array([o.cx if o else 0.0 for o in outlines])
    cys = np.array([o.cy if o else 0.0 for o in outlines])
    # interior: the outline shrunk by the blurred rim. Along a line the rim is left out in full
    # (h_shrink); the first and last lines, which carry band information, lose only VERT_SHRINK
    conics, hsh = [], np.zeros(K)
    for k, o in enumerate(outlines):
        if o is None:
            conics.append(np.array([1.0, 0, 1.0, 0, 0, 1.0]))  # empty
            continue
        shrink = min(1.0 + 0.1 * o.radius, 0.3 * o.radius)
        sv = min(VERT_SHRINK, shrink)
        hsh[k] = shrink - sv
        a, b = o.a - sv, o.b - sv
        conics.append(conic_of(o.cx, o.cy, a, b, o.angle_rad) if b > 0.5 else np.array([1.0, 0, 1.0, 0, 0, 1.0]))
    A, B, C, D, E, F = np.stack(conics, 1)[:, :, None]
    yv = rows
    bq = B * yv + D
    cq = C * yv * yv + E * yv + F
    disc = bq * bq - 4 * A * cq
    sq = np.sqrt(np.maximum(disc, 0.0))
    xlo = np.ceil((-bq - sq) / (2 * A) + hsh[:, None])
    xhi = np.floor((-bq + sq) / (2 * A) - hsh[:, None])
    xx = (np.arange(Wd) * cs)[None, None, :]
    inside = (disc[..., None] > 0) & (xx >= xlo[..., None]) & (xx <= xhi[..., None]) & dil
    n = inside.sum(2).astype(np.float64)
    ssum = np.where(inside, V, 0.0).sum(2)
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
    del cxs, cys
    return out


def kernel_rows(dark_band_rows: float) -> int:
    return int(math.ceil(dark_band_rows)) + 2

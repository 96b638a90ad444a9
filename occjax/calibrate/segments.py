"""Split a calibration recording into static segments and pool the LED detections per segment.

Calibration captures are held still at each pose for a moment. Motion between consecutive frames
is measured from the IMU attitude (angle between successive roll/pitch[/yaw] readings) and/or the
image points (median displacement of each point to its nearest neighbour in the previous frame);
a segment is a maximal run of frames whose every transition is below the thresholds, at least
``min_frames`` long. Within a segment the detections of one LED are pooled: centre = median,
ID = majority vote of the decoded IDs (ties or no ID -> unknown), so IDs that need several
frames to decode, or flicker between frames, still come out per pose.
"""

from __future__ import annotations

import math
from collections import Counter

import numpy as np


def attitude_motion_deg(roll, pitch, yaw=None) -> np.ndarray:
    """(N,) angle (deg) between the camera attitude at frame i and i-1 (0 for frame 0).

    Uses the rotation angle of ``R_wc(i-1)^T R_wc(i)`` (yaw ignored where NaN/None)."""
    from occjax.geometry import attitude_to_R_wc

    roll, pitch = np.asarray(roll, np.float64), np.asarray(pitch, np.float64)
    y = np.zeros_like(roll) if yaw is None else np.nan_to_num(np.asarray(yaw, np.float64), nan=0.0)
    R = np.asarray(attitude_to_R_wc(roll, pitch, y))
    if len(R) < 2:
        return np.zeros(len(R))
    tr = np.einsum("nij,nij->n", R[:-1], R[1:])
    ang = np.degrees(np.arccos(np.clip((tr - 1) / 2, -1, 1)))
    return np.concatenate([[0.0], ang])


def image_motion_px(points) -> np.ndarray:
    """(N,) median nearest-neighbour displacement (px) of frame i's points from frame i-1's.

    points: list of (K_i, 2) arrays (any IDs, may be empty); NaN where either frame is empty."""
    out = np.full(len(points), np.nan)
    if len(points):
        out[0] = 0.0
    for i in range(1, len(points)):
        a, b = np.asarray(points[i - 1], float).reshape(-1, 2), np.asarray(points[i], float).reshape(-1, 2)
        if len(a) and len(b):
            d = np.sqrt(((b[:, None] - a[None]) ** 2).sum(-1)).min(1)
            out[i] = float(np.median(d))
    return out


def static_segments(
    attitude_deg_motion=None,
    image_px_motion=None,
    *,
    max_deg=2.0,
    max_px=3.0,
    min_frames=3,
    n_frames=None,
) -> list[tuple[int, int]]:
    """Static segments ``[(start, stop), ...]`` (stop exclusive) from per-frame motions.

    A transition i-1 -> i is static when the attitude motion is <= ``max_deg`` and the image
    motion <= ``max_px`` (each criterion only where given and finite; a NaN image motion, e.g. no
    LED in view, is not static).
    """
    arrs = [a for a in (attitude_deg_motion, image_px_motion) if a is not None]
    if not arrs and n_frames is None:
        raise ValueError("give attitude motion and/or image motion")
    n = len(arrs[0]) if arrs else int(n_frames)
    still = np.ones(n, bool)
    if attitude_deg_motion is not None:
        a = np.asarray(attitude_deg_motion, float)
        still &= np.where(np.isfinite(a), a <= max_deg, True)
    if image_px_motion is not None:
        m = np.asarray(image_px_motion, float)
        still &= np.isfinite(m) & (m <= max_px)
    segs, start = [], 0
    for i in range(1, n + 1):
        if i == n or not still[i]:
            if i - start >= min_frames:
                segs.append((start, i))
            start = i
    return segs


def pool_segment(detections, link_px=4.0):
    """Pool one segment's detections into one point per LED.

    detections: list over the segment's frames of lists of ``(id, u, v)`` (id < 0 = unknown).
    Detections are linked across frames by proximity (within ``link_px`` of a cluster's running
    median). Returns a list of dicts: id (majority of the known IDs, -1 if none or tied), u, v
    (median px), n (detections), scatter_px (rms distance to the median), id_votes (Counter).
    """
    clusters: list[dict] = []
    for dets in detections:
        for i, u, v in dets:
            best, bd = None, link_px
            for c in clusters:
                d = math.hypot(u - c["cu"], v - c["cv"])
                if d < bd:
                    best, bd = c, d
            if best is None:
                best = dict(us=[], vs=[], ids=[])
                clusters.append(best)
            best["us"].append(float(u))
            best["vs"].append(float(v))
            best["ids"].append(int(i))
            best["cu"], best["cv"] = float(np.median(best["us"])), float(np.median(best["vs"]))
    out = []
    for c in clusters:
        votes = Counter(i for i in c["ids"] if i >= 0)
        top = votes.most_common(2)
        led_id = top[0][0] if top and (len(top) == 1 or top[0][1] > top[1][1]) else -1
        us, vs = np.array(c["us"]), np.array(c["vs"])
        scatter = float(np.sqrt(np.mean((us - c["cu"]) ** 2 + (vs - c["cv"]) ** 2)))
        out.append(dict(id=led_id, u=c["cu"], v=c["cv"], n=len(us), scatter_px=scatter, id_votes=votes))
    return out


def pooled_points(frames_detections, segments, link_px=4.0, min_detections=2, sigma_floor_px=0.05):
    """Per segment, pooled points ``(id, u, v, sigma_px)`` for the bundle (one 'frame' per pose).

    frames_detections: list over all frames of lists of ``(id, u, v)``. The per-detection centre
    noise is estimated from the pooled scatter (all segments, clusters with >= 2 detections) and
    each pooled centre gets ``sigma = max(sigma_det / sqrt(n), sigma_floor_px)``.
    Returns (points per segment, sigma_det_px).
    """
    pooled = [pool_segment(frames_detections[a:b], link_px) for a, b in segments]
    num, den = 0.0, 0
    for seg in pooled:
        for p in seg:
            if p["n"] >= 2:
                num += p["scatter_px"] ** 2 * p["n"]
                den += 2 * (p["n"] - 1)  # two coordinates, one median each (approx.)
    sigma_det = math.sqrt(num / den) if den else 0.3
    pts = []
    for seg in pooled:
        pts.append(
            [
                (p["id"], p["u"], p["v"], max(sigma_det / math.sqrt(p["n"]), sigma_floor_px))
                for p in seg
                if p["id"] >= 0 and p["n"] >= min_detections
            ]
        )
    return pts, sigma_det

"""Glue from recordings to bundle arrays: detections per frame -> static poses -> arrays.

Detections come from the decoder (:func:`occjax.decode.decode_recording`: per frame, LEDs with
``id`` (None/-1 = unknown) and ``center_px``) or from a points CSV (``frame,id,u_px,v_px``,
optional ``sigma_px``). Static segments (:mod:`occjax.calibrate.segments`) turn each held pose
into one bundle 'frame' with pooled centres and majority-vote IDs.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from occjax.calibrate.segments import attitude_motion_deg, image_motion_px, pooled_points, static_segments


@dataclass
class CaptureArrays:
    world: np.ndarray  # (F, L, 3) m
    uv: np.ndarray  # (F, L, 2) px
    mask: np.ndarray  # (F, L)
    sigma: np.ndarray  # (F, L) px
    resolution: tuple[int, int]
    poses: list[dict]  # per bundle frame: recording, start, stop (frames of the recording)
    n_frames_total: int
    sigma_detection_px: float | None
    radius: np.ndarray | None = None  # (F, L) m the LED discs' radii (0: unknown), or None


def detections_from_decode(result, tones: dict | None = None, tone_tolerance: float = 0.03):
    """DecodeResult (or its dict) -> per-frame lists of (id, u, v); unknown id -> -1.

    ``tones`` (id -> Hz, tone recordings): a detection the decoder left without an ID gets the
    ID of the nearest tone of its own per-frame ``freq_hz`` (within ``tone_tolerance``), so a
    track the decoder's tracker carried across a pose change (and hence judged ambiguous) still
    yields per-frame IDs; the per-segment majority vote then settles them.
    """
    frames = result.frames if hasattr(result, "frames") else result["frames"]
    n = max((int(f["index"]) for f in frames), default=-1) + 1
    out: list[list] = [[] for _ in range(n)]
    if tones:
        from occjax.decode.tone import nearest_tone
    for f in frames:
        for led in f.get("leds", []):
            c = led.get("center_px")
            if c is None or not all(math.isfinite(float(x)) for x in c):
                continue
            i = led.get("id")
            fr = led.get("freq_hz")
            if i is None and led.get("reflection_of") is not None:
                continue  # a fainter copy of an LED the decoder assigned in this frame
            if i is None and tones and fr is not None and math.isfinite(float(fr)):
                i = nearest_tone(float(fr), tones, tone_tolerance)[0]
            out[int(f["index"])].append((-1 if i is None else int(i), float(c[0]), float(c[1])))
    return out


def read_points_csv(path, n_frames=None) -> list[list[tuple]]:
    """``frame,id,u_px,v_px[,sigma_px]`` CSV -> per-frame lists of (id, u, v[, sigma])."""
    p = Path(path)
    try:
        rows = list(csv.DictReader(p.read_text().splitlines()))
    except OSError as exc:
        raise ValueError(f"{p}: cannot read points file: {exc}") from exc
    need = ("frame", "id", "u_px", "v_px")
    if not rows or any(k not in rows[0] for k in need):
        raise ValueError(f"{p}: expected a header with columns {','.join(need)}[,sigma_px]")
    out: dict[int, list] = {}
    for k, r in enumerate(rows, start=2):
        try:
            f, i = int(r["frame"]), int(r["id"])
            u, v = float(r["u_px"]), float(r["v_px"])
            s = float(r["sigma_px"]) if r.get("sigma_px") not in (None, "") else None
        except ValueError as exc:
            raise ValueError(f"{p}: line {k}: {exc}") from exc
        if f < 0:
            raise ValueError(f"{p}: line {k}: field 'frame': negative frame {f}")
        out.setdefault(f, []).append((i, u, v) if s is None else (i, u, v, s))
    n = max(out, default=-1) + 1 if n_frames is None else n_frames
    return [out.get(f, []) for f in range(n)]


def poses_from_detections(dets, imu=None, *, segment=True, min_frames=3, max_deg=2.0, max_px=3.0):
    """Per-frame detections -> (pose points, segments, sigma_det).

    segment=False: every frame is its own pose (points keep their own sigma if given)."""
    if not segment:
        segs = [(i, i + 1) for i in range(len(dets))]
        pts = [[d if len(d) > 3 else (*d, math.nan) for d in fr if d[0] >= 0] for fr in dets]
        return pts, segs, None
    att = None
    if imu is not None and len(imu) == len(dets):
        att = attitude_motion_deg(imu["roll_rad"], imu["pitch_rad"], imu["yaw_rad"])
    img = image_motion_px([np.array([(d[1], d[2]) for d in fr]).reshape(-1, 2) for fr in dets])
    segs = static_segments(att, img, max_deg=max_deg, max_px=max_px, min_frames=min_frames)
    pts, sdet = pooled_points([[d[:3] for d in fr] for fr in dets], segs, min_detections=max(2, min_frames // 2))
    return pts, segs, sdet


def build_arrays(per_rec) -> CaptureArrays:
    """per_rec: list of dicts with keys points (per pose lists of (id, u, v, sigma)), segments,
    leds (id -> (3,)), resolution, name, n_frames, optionally radii (id -> disc radius, m).
    Concatenates poses of all recordings."""
    from occjax.calibrate.focal import arrays_from_points

    res = {tuple(r["resolution"]) for r in per_rec}
    if len(res) != 1:
        raise ValueError(f"recordings have different resolutions {sorted(res)}: calibrate each separately")
    parts, poses = [], []
    for r in per_rec:
        world, uv, mask, sigma, ids = arrays_from_points(r["points"], r["leds"])
        radii = r.get("radii") or {}
        rad = np.array([float(radii.get(int(i)) or 0.0) for i in ids])
        parts.append((world, uv, mask, sigma, rad))
        poses += [dict(recording=r["name"], start=a, stop=b) for a, b in r["segments"]]
    L = max(p[1].shape[1] for p in parts)
    W, U, M, S, Rd = [], [], [], [], []
    for world, uv, mask, sigma, rad in parts:
        F, l = mask.shape
        pad = L - l
        W.append(np.broadcast_to(np.pad(world, ((0, pad), (0, 0))), (F, L, 3)))
        U.append(np.pad(uv, ((0, 0), (0, pad), (0, 0))))
        M.append(np.pad(mask, ((0, 0), (0, pad))))
        S.append(np.pad(sigma, ((0, 0), (0, pad)), constant_values=np.nan))
        Rd.append(np.broadcast_to(np.pad(rad, (0, pad)), (F, L)))
    sd = [r.get("sigma_det") for r in per_rec if r.get("sigma_det") is not None]
    return CaptureArrays(
        world=np.concatenate(W),
        uv=np.concatenate(U),
        mask=np.concatenate(M),
        sigma=np.concatenate(S),
        resolution=next(iter(res)),
        poses=poses,
        n_frames_total=sum(r["n_frames"] for r in per_rec),
        sigma_detection_px=float(np.median(sd)) if sd else None,
        radius=np.concatenate(Rd),
    )

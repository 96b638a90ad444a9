"""The naive baseline of ``bench_e2e``: threshold + FFT + ``cv2.solvePnP``, frame by frame, no JAX.

    python benchmarks/naive_pipeline.py REC... [--json]

What a user would write in an afternoon with NumPy and OpenCV, kept independent of occjax (it
imports neither occjax nor JAX, so its start-up is Python + NumPy + OpenCV only):

1. per frame: ``cv2.imread`` (grey), Otsu threshold, a vertical closing of two band periods so
   each banded LED is one blob, ``cv2.connectedComponentsWithStats``;
2. per blob: the mean row profile, ``np.fft.rfft`` (zero-padded), the peak frequency -> symbol
   0/1 by the nearer subcarrier; blobs without a clear peak (steady lamps) are dropped;
3. blobs tracked by the nearest centroid of the previous frame; a track's symbol stream is
   matched to every (ID, phase) of the paper's packet (sync ``00`` + Manchester, MSB first);
4. per frame with >= 4 identified LEDs: ``cv2.solvePnP`` (SQPnP: global, no initial guess; IPPE
   is ~1 cm worse on these near fronto-parallel views) with the recording's K, camera position
   ``-R^T t``.

Prints one JSON line per recording (frames, located, wall time, median error against truth.csv).
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np


def _packet(led_id: int, id_bits: int) -> list[int]:
    bits = [(led_id >> (id_bits - 1 - k)) & 1 for k in range(id_bits)]
    return [0, 0] + [s for b in bits for s in ((1, 0) if b else (0, 1))]


def _frame_names(rec: Path, meta: dict) -> list[Path]:
    fr = meta["frames"]
    if isinstance(fr, list):
        return [rec / n for n in fr]
    return [rec / (fr["pattern"] % (fr.get("start", 0) + i)) for i in range(fr["count"])]


def blobs(img: np.ndarray, period_rows: float, min_area: int = 80):
    """(centroids (K, 2) px, boxes (K, 4) x, y, w, h) of the banded bright blobs."""
    _, mask = cv2.threshold(img, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
    k = max(3, int(round(2 * period_rows)) | 1)
    mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, np.ones((k, 1), np.uint8))
    n, _, stats, cent = cv2.connectedComponentsWithStats(mask)
    keep = stats[1:, cv2.CC_STAT_AREA] >= min_area
    return cent[1:][keep], stats[1:, :4][keep]


def symbol(img, box, row_time_s, f0, f1):
    """0 / 1 from the FFT peak of the blob's mean row profile; None without a clear peak."""
    x, y, w, h = box
    prof = img[y : y + h, x + w // 4 : x + w - w // 4].astype(np.float64).mean(1)
    mean = prof.mean()
    win = np.hanning(prof.size)
    n = 1024
    spec = np.abs(np.fft.rfft((prof - mean) * win, n)) * 2 / win.sum()  # sinusoid amplitudes
    freqs = np.fft.rfftfreq(n, row_time_s)
    band = (freqs > 0.5 * min(f0, f1)) & (freqs < 1.5 * max(f0, f1))
    if not band.any() or spec[band].max() < 0.1 * mean:  # a steady lamp: no bands
        return None
    f = freqs[band][np.argmax(spec[band])]
    return 0 if abs(f - f0) < abs(f - f1) else 1


def fit_recording(rec: Path) -> dict:
    t0 = time.perf_counter()
    meta = json.loads((rec / "meta.json").read_text())
    cam, mod = meta["camera"], meta["modulation"]
    tr = meta.get("row_time_s") or cam.get("row_time_s")
    f0, f1, id_bits = mod["f0_hz"], mod["f1_hz"], mod.get("id_bits", 5)
    leds = {led["id"]: np.array(led["position_m"], float) for led in meta["leds"]}
    K = np.array([[cam["fx"], 0, cam["cx"]], [0, cam["fy"], cam["cy"]], [0, 0, 1.0]])
    period = 1.0 / (min(f0, f1) * tr)
    tracks: list[dict] = []  # {"c": last centroid, "sym": {frame: symbol}}
    per_frame: list[list[tuple[int, np.ndarray]]] = []  # (track, centroid)
    for i, path in enumerate(_frame_names(rec, meta)):
        img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        seen = []
        if img is not None:
            cents, boxes = blobs(img, period)
            for c, b in zip(cents, boxes, strict=True):
                s = symbol(img, b, tr, f0, f1)
                if s is None:
                    continue
                d = [np.hypot(*(t["c"] - c)) for t in tracks]
                j = int(np.argmin(d)) if d and min(d) < 0.5 * max(b[2], b[3]) else len(tracks)
                if j == len(tracks):
                    tracks.append({"c": c, "sym": {}})
                tracks[j]["c"] = c
                tracks[j]["sym"][i] = s
                seen.append((j, c))
        per_frame.append(seen)
    n = len(per_frame)
    packets = {led_id: np.array(_packet(led_id, id_bits)) for led_id in leds}
    P = 2 + 2 * id_bits
    scores = []  # (mismatch fraction, track, ID) at each pair's best phase
    for j, t in enumerate(tracks):
        if len(t["sym"]) < P:
            continue
        frames = np.array(sorted(t["sym"]))
        syms = np.array([t["sym"][f] for f in frames])
        for led_id, pk in packets.items():
            m = min(int(np.sum(pk[(frames + ph) % P] != syms)) for ph in range(P))
            scores.append((m / syms.size, j, led_id))
    track_id: dict[int, int] = {}
    for frac, j, led_id in sorted(scores):  # greedy: best pairs first, each track and ID once
        if frac <= 0.35 and j not in track_id and led_id not in track_id.values():
            track_id[j] = led_id
    truth = _truth(rec)
    positions, errors = [], []
    for i, seen in enumerate(per_frame):
        ids = [(track_id[j], c) for j, c in seen if j in track_id]
        if len({k for k, _ in ids}) < 4:
            continue
        obj = np.array([leds[k] for k, _ in ids])
        img_pts = np.array([c for _, c in ids])
        ok, rvec, tvec = cv2.solvePnP(obj, img_pts, K, None, flags=cv2.SOLVEPNP_SQPNP)
        if not ok:
            continue
        R, _ = cv2.Rodrigues(rvec)
        pos = (-R.T @ tvec).ravel()
        positions.append(pos)
        if i in truth:
            errors.append(float(np.linalg.norm(pos - truth[i])))
    return {
        "recording": str(rec),
        "frames": n,
        "located": len(positions),
        "wall_s": time.perf_counter() - t0,
        "median_error_m": float(np.median(errors)) if errors else None,
    }


def _truth(rec: Path) -> dict[int, np.ndarray]:
    p = rec / "truth.csv"
    if not p.is_file():
        return {}
    with open(p, newline="") as f:
        return {
            int(r["frame"]): np.array([float(r["x_m"]), float(r["y_m"]), float(r["z_m"])]) for r in csv.DictReader(f)
        }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("recordings", nargs="+")
    args = ap.parse_args(argv)
    for r in args.recordings:
        print(json.dumps(fit_recording(Path(r))), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

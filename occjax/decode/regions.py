"""LED region detection on a downscaled copy of the frame.

Frames are first brought to one orientation: the readout axis is along rows (``readout_axis="cols"``
frames are transposed), so every later stage reads time down the rows. A bright LED crossed by
rolling-shutter bands thresholds into a stack of stripes; a morphological closing along the readout
axis whose length exceeds the widest dark band (half a period of the lowest subcarrier,
``1 / (2 f_min row_time_s)`` rows) merges them into one region. Regions touching the image border
are flagged ``cut`` (their centre is biased) and not measured.
"""

from __future__ import annotations

import dataclasses
import math
import threading

import cv2
import numpy as np


def prepare(image: np.ndarray, readout_axis: str = "rows", out=None):
    """Native-depth gray view with the readout axis along rows, and the factor to [0, 1].

    (H, W) or (H, W, 3|4) uint8/uint16/float -> ((H', W') array, scale). Colour is converted to
    luminance by OpenCV; nothing is converted to float here (crops are, later), which keeps the
    per-frame cost low. out: optional ``out(shape, dtype) -> array`` giving the buffer that a
    converted or transposed frame is written into (:func:`frame_buffers`); None: a fresh array.
    """
    img = np.asarray(image)
    if img.ndim == 3:
        if img.shape[2] == 4:
            img = img[..., :3]
        if img.shape[2] != 3:
            raise ValueError(f"image must be gray or 3-channel colour, got shape {img.shape}")
        if img.dtype not in (np.uint8, np.uint16, np.float32):
            img = img.astype(np.float32)
        img = np.ascontiguousarray(img)
        dst = None if out is None or readout_axis == "cols" else out(img.shape[:2], img.dtype)
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY, dst)
    elif img.ndim != 2:
        raise ValueError(f"image must be 2-D (gray) or 3-D (colour), got shape {img.shape}")
    if img.dtype not in (np.uint8, np.uint16, np.float32):
        img = img.astype(np.float32)
    scale = {np.dtype(np.uint8): 1 / 255.0, np.dtype(np.uint16): 1 / 65535.0}.get(img.dtype, 1.0)
    if readout_axis == "cols":  # cv2.transpose is blocked: ~18x faster than a NumPy copy of img.T
        img = np.ascontiguousarray(img)
        dst = None if out is None else out(img.shape[::-1], img.dtype)
        return cv2.transpose(img, dst), scale
    img = orient(img, readout_axis)
    return np.ascontiguousarray(img), scale


_BUFFERS = threading.local()  # per thread: the oriented frames' buffers of the last batch, by slot


def frame_buffers():
    """A ``prepare(..., out=)`` allocator for one batch: its i-th call returns the i-th of this
    thread's buffers (reused from the previous batch when its shape and dtype match).

    A transposed or colour-converted frame is a fresh array of the frame's size (2 MB for 1080p),
    above glibc's mmap threshold; with several frames alive at once (a batch) the freed ones are
    trimmed from the heap and the next batch's page-fault again, ~500 faults = ~2 ms per 1080p
    frame (docs/performance.md, round 8). Buffers beyond ``max_bytes`` together are not kept.
    The caller must not keep the frames past the thread's next batch."""
    kept = getattr(_BUFFERS, "bufs", None)
    if kept is None:
        kept = _BUFFERS.bufs = []
    slot = [0]

    def out(shape, dtype):
        i = slot[0]
        slot[0] += 1
        shape, dtype = tuple(int(n) for n in shape), np.dtype(dtype)
        if i < len(kept) and kept[i].shape == shape and kept[i].dtype == dtype:
            return kept[i]
        buf = np.empty(shape, dtype)
        if i <= len(kept) and sum(b.nbytes for b in kept[:i]) + buf.nbytes <= BUFFER_BYTES:
            kept[i:] = [buf]
        return buf

    return out


BUFFER_BYTES = 64 << 20  # the most that frame_buffers keeps per thread


def orient(gray: np.ndarray, readout_axis: str) -> np.ndarray:
    """View with the readout axis along rows."""
    if readout_axis == "rows":
        return gray
    if readout_axis == "cols":
        return gray.T
    raise ValueError(f"readout_axis must be 'rows' or 'cols', got {readout_axis!r}")


def detection_scale(shape: tuple[int, int], min_led_px: float = 20.0) -> int:
    """Integer downscale for detection: about 500 px on the long side, smallest LED >= ~5 px."""
    by_size = math.ceil(max(shape) / 500.0)
    by_led = max(1, int(min_led_px // 5))
    return max(1, min(by_size, by_led))


@dataclasses.dataclass(frozen=True)
class Regions:
    """Candidate regions in full-resolution (oriented) pixels.

    boxes: (N, 4) int x0, y0, x1, y1 (exclusive ends), already padded by ``margin``;
    cut: (N,) bool, touching the image border; area_px: (N,) float full-res area estimate;
    contours: the downscaled outer contour of each box, ``scale`` the downscale factor;
    background, noise: frame background level and its noise (gray units).
    """

    boxes: np.ndarray
    cut: np.ndarray
    area_px: np.ndarray
    contours: list
    ids: np.ndarray
    scale: int
    background: float
    noise: float


def detect_regions(
    gray: np.ndarray,
    dark_band_rows: float,
    *,
    scale: float = 1.0,
    min_led_px: float = 20.0,
    rel_threshold: float = 0.04,
    abs_threshold: float = 0.02,
) -> Regions:
    """Find bright band-stacks in an oriented frame (readout along rows); ``gray * scale`` in [0, 1].

    dark_band_rows: widest expected dark band in full-res rows (``1 / (2 f_min row_time_s)``).
    A pixel is "bright" above ``background + max(8 noise, abs_threshold, rel_threshold (peak - background))``.
    """
    h, w = gray.shape
    s = detection_scale(gray.shape, min_led_px)
    if s == 1:
        small = gray
    elif s < 4:
        small = cv2.resize(gray, (w // s, h // s), interpolation=cv2.INTER_AREA)
    else:
        # bands vary along the readout axis only: average s lines (INTER_AREA) but take every s-th
        # column. (Not for speed: OpenCV's integer 2-D area resize costs the same. A full s x s
        # average lowers the noise to sigma / s and finds dim LEDs at high ISO, but its lower 8-sigma
        # threshold lets dim ambient blobs' tails merge with LEDs - tests/test_decode_frame.py
        # test_led_near_dim_blobs_* lose 1-3 of 6 LEDs; both wait for a local background.)
        cols = np.ascontiguousarray(gray[:, : (w // s) * s : s])
        small = cv2.resize(cols, (cols.shape[1], h // s), interpolation=cv2.INTER_AREA)
    sh, sw = small.shape
    sc32 = np.float32(scale)
    sub = small[:: max(1, sh // 64), :: max(1, sw // 64)].ravel()
    lut = small.dtype == np.uint8
    if lut:
        bg, noise = _bg_noise_u8(sub, sc32)
    else:
        sub = sub.astype(np.float32) * sc32
        bg = _median(sub)
        noise = float(1.4826 * _median(np.abs(sub - np.float32(bg))))
    # 8-bit frames stay 8-bit: x -> float32(x) * scale is monotonic, so the peak is the scaled
    # maximum and the threshold one 8-bit level (the same mask as on the float image)
    peak = float(np.float32(small.max()) * sc32) if lut else float((small.astype(np.float32) * sc32).max())
    thr = bg + max(8.0 * noise, abs_threshold, rel_threshold * (peak - bg))
    if peak <= thr:
        return Regions(
            np.zeros((0, 4), np.int64), np.zeros(0, bool), np.zeros(0), [], np.zeros(0, np.int64), s, bg, noise
        )
    if lut:
        # x -> float32(x) * scale is increasing: "above thr" is "above the last 8-bit level at or below it"
        level = int(np.count_nonzero(np.arange(256, dtype=np.float32) * sc32 <= thr)) - 1
        mask = cv2.threshold(small, level, 1, cv2.THRESH_BINARY)[1]
    else:
        mask = (small.astype(np.float32) * sc32 > thr).astype(np.uint8)
    kh = int(math.ceil(dark_band_rows / s)) + 2
    kh = min(kh, max(3, sh // 4))
    mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, np.ones((kh, 3), np.uint8))
    # external contours are several times faster than connectedComponentsWithStats here
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    min_side = max(2.0, 0.4 * min_led_px / s)  # a dark band may hide the top and bottom rows
    kept, rects = [], []
    for c in contours:
        if len(c) < 4:
            continue
        rx, ry, rw, rh = cv2.boundingRect(c)
        if rw >= min_side and rh >= min_side:
            for cc in _split_cores(small, c, (rx, ry, rw, rh), bg / float(sc32), kh, min_side):
                kept.append(cc)
                rects.append(cv2.boundingRect(cc))
    st = np.asarray(rects, np.int64).reshape(-1, 4)
    x0, y0 = st[:, 0], st[:, 1]
    x1, y1 = x0 + st[:, 2], y0 + st[:, 3]
    cut = (x0 == 0) | (y0 == 0) | (x1 == sw) | (y1 == sh)
    pad = s + 3 + (0.1 * np.maximum(st[:, 2], st[:, 3]) * s).astype(np.int64)
    boxes = (
        np.stack(
            [
                np.maximum(0, x0 * s - pad),
                np.maximum(0, y0 * s - pad),
                np.minimum(w, x1 * s + pad),
                np.minimum(h, y1 * s + pad),
            ],
            axis=1,
        )
        .astype(np.int64)
        .reshape(-1, 4)
    )
    area = np.array([cv2.contourArea(c) for c in kept], np.float64) * s * s
    return Regions(boxes, cut, area, kept, np.arange(len(kept)), s, bg, noise)


def _split_cores(small, contour, rect, bg_native: float, kh: int, min_side: float, frac: float = 0.5) -> list:
    """The contour, or one contour per LED core when several LEDs' halos (glare, scatter) have
    joined them into one region above the detection threshold: within the region, the parts
    above ``frac`` of its peak (over the background), closed along the readout like the
    detection, are the discs; two or more of them of LED size are split apart."""
    rx, ry, rw, rh = rect
    if max(rw, rh) < 1.4 * min(rw, rh) and cv2.contourArea(contour) > 0.7 * rw * rh:
        return [contour]  # one round blob (a disc fills pi/4 of its box): not several LEDs
    sub = small[ry : ry + rh, rx : rx + rw]
    inside = np.zeros((rh, rw), np.uint8)
    cv2.drawContours(inside, [contour], 0, 1, thickness=cv2.FILLED, offset=(-rx, -ry))
    peak = float(sub[inside > 0].max())
    level = bg_native + frac * (peak - bg_native)
    core = ((sub > level) & (inside > 0)).astype(np.uint8)
    core = cv2.morphologyEx(core, cv2.MORPH_CLOSE, np.ones((kh, 3), np.uint8))
    parts, _ = cv2.findContours(core, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    cores, sides = [], []
    for c in parts:
        _, _, w, h = cv2.boundingRect(c)
        if len(c) < 4 or w < min_side or h < min_side:
            continue
        # a disc (its stripes closed): compact and round, not a lit wall's patch or a streak
        if cv2.contourArea(c) < 0.5 * w * h or max(w, h) > 2.5 * min(w, h):
            return [contour]
        cores.append(c + np.array([rx, ry], dtype=c.dtype))
        sides.append(max(w, h))
    if len(cores) < 2 or max(sides) > 3 * min(sides):
        return [contour]
    return cores


def _median(a: np.ndarray) -> float:
    """np.median of a 1-D array (same value: partition, mean of the two middle ones if even),
    without np.median's generic-axis overhead."""
    n = a.size
    h = n // 2
    if n % 2:
        return float(np.partition(a, h)[h])
    part = np.partition(a, (h - 1, h))
    return float(np.mean(part[h - 1 : h + 1]))


def _kth_pair(v: np.ndarray, c: np.ndarray) -> float:
    """Median of the multiset {v[i] x c[i]} with v ascending, as :func:`_median` computes it."""
    n = int(c.sum())
    cum = np.cumsum(c)
    h = n // 2
    if n % 2:
        return float(v[np.searchsorted(cum, h, side="right")])
    i0, i1 = np.searchsorted(cum, (h - 1, h), side="right")
    return float((v[i0] + v[i1]) / v.dtype.type(2))  # = np.mean of the two (same dtype, same rounding)


def _bg_noise_u8(sub: np.ndarray, sc32: np.float32):
    """Median and 1.4826 x MAD of ``float32(sub) * sc32`` for uint8 ``sub`` from its 256-bin
    histogram: the same order statistics as sorting the scaled values, without the sort."""
    cnt = np.bincount(sub, minlength=256)
    vals = np.arange(256, dtype=np.float32) * sc32
    bg = _kth_pair(vals, cnt)
    d = np.abs(vals - np.float32(bg))
    o = np.argsort(d, kind="stable")
    return bg, float(1.4826 * _kth_pair(d[o], cnt[o]))


def region_masks(regions: Regions, ks) -> list[np.ndarray]:
    """Full-res bool masks (each of box k's size) for the regions ks: the filled downscaled
    contour k, dilated by >= 3 px (its own contour only: a neighbour inside the box stays out)."""
    s = regions.scale
    d = 2 * int(math.ceil(3.0 / s)) + 1
    kernel = np.ones((d, d), np.uint8)
    boxes = regions.boxes.tolist()
    out = []
    for k in ks:
        x0, y0, x1, y1 = boxes[k]
        sx0, sy0 = x0 // s, y0 // s
        small = np.zeros((-(-y1 // s) - sy0, -(-x1 // s) - sx0), np.uint8)
        cv2.drawContours(small, regions.contours, k, 1, thickness=cv2.FILLED, offset=(-sx0, -sy0))
        small = cv2.dilate(small, kernel)
        if s > 1:  # nearest-neighbour upscale by the integer factor (each pixel -> an s x s block)
            small = cv2.resize(small, (small.shape[1] * s, small.shape[0] * s), interpolation=cv2.INTER_NEAREST)
        oy, ox = y0 - sy0 * s, x0 - sx0 * s
        lab = small[oy : oy + (y1 - y0), ox : ox + (x1 - x0)]
        if lab.shape != (y1 - y0, x1 - x0):  # (the upscaled canvas always covers the box)
            full = np.zeros((y1 - y0, x1 - x0), np.uint8)
            full[: lab.shape[0], : lab.shape[1]] = lab
            lab = full
        out.append(lab.view(bool))  # 0/1 bytes
    return out

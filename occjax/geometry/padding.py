"""Fixed shapes for compiled code: size buckets, padding along axis 0, ragged frames -> padded arrays.

Batched solvers compile once per array shape, so variable counts (LEDs per frame, frames per
recording) are rounded up to a few bucket sizes and padded; padded entries are masked out
(``mask`` False) and hold finite filler values.
"""

from __future__ import annotations

import numpy as np


def bucket(n: int, smallest: int = 4, largest: int | None = None) -> int:
    """Padded size for a count ``n``: the smallest power of two >= max(n, ``smallest``); above
    ``largest`` (a power of two) the next multiple of ``largest`` instead (linear growth)."""
    b = int(smallest)
    while b < n and (largest is None or b < largest):
        b *= 2
    if n <= b:
        return b
    return int(largest) * -(-int(n) // int(largest))


def frame_bucket(n: int) -> int:
    """Padded frame-axis size of the multi-frame (bundle) solvers: 16, 32, ..., 256, then multiples of 256."""
    return bucket(n, 16, 256)


def recording_bucket(n: int) -> int:
    """Padded frame-axis size of the recording model (:mod:`occjax.geometry.recording`): 16, 32,
    then four sizes per octave (40, 48, 56, 64, 80, ..., 128, 160, 192, 224, 256, 320, ...), so at
    most 25 % of the frames are padding (a power-of-two bucket padded 150 frames to 256: 70 % more work
    in every Levenberg-Marquardt iteration) for about four compiled programs per doubling."""
    n = max(int(n), 1)
    if n <= 32:
        return 16 if n <= 16 else 32
    step = 1 << max((n - 1).bit_length() - 3, 0)  # a quarter of the octave [2^k, 2^(k+1)) holding n - 1
    return step * -(-n // step)


def pad_axis0(a, n: int, value=0):
    """``a`` padded along axis 0 to length ``n`` with ``value`` (same dtype; unchanged if already n)."""
    a = np.asarray(a)
    if a.shape[0] == n:
        return a
    if a.shape[0] > n:
        raise ValueError(f"pad_axis0: length {a.shape[0]} > {n}")
    return np.concatenate([a, np.full((n - a.shape[0],) + a.shape[1:], value, dtype=a.dtype)], 0)


def pad_frames(image_points_list, led_world_list, n_max=None):
    """Stack frames with different LED counts into padded arrays for the batched solvers.

    image_points_list: sequence of (N_i, 2) px; led_world_list: sequence of (N_i, 3) m.
    Returns (image_points (B, n, 2), led_world (B, n, 3), mask (B, n)) with n = n_max or
    :func:`bucket` of the largest N_i (fewer distinct shapes -> fewer compilations). Valid LEDs
    come first in each frame.
    """
    if len(image_points_list) != len(led_world_list):
        raise ValueError("pad_frames: image_points_list and led_world_list differ in length")
    counts = [len(p) for p in image_points_list]
    n = n_max if n_max is not None else bucket(max(counts, default=0))
    if max(counts, default=0) > n:
        raise ValueError(f"pad_frames: a frame has {max(counts)} LEDs > n_max = {n}")
    B = len(counts)
    uv, lw, m = np.zeros((B, n, 2)), np.zeros((B, n, 3)), np.zeros((B, n), bool)
    for b, (p, w) in enumerate(zip(image_points_list, led_world_list, strict=True)):
        k = len(p)
        uv[b, :k], lw[b, :k], m[b, :k] = np.asarray(p, float).reshape(k, 2), np.asarray(w, float).reshape(k, 3), True
    return uv, lw, m


def stack_by_id(frames, led_map, columns=None, width: int = 2):
    """Ragged detections keyed by LED ID -> padded arrays.

    frames: per frame, an iterable of (id, values) with ``values`` a sequence of ``width`` numbers
    (e.g. u, v px); IDs not in ``led_map`` (id -> (3,) m) are skipped, and an ID seen twice in a
    frame is dropped (both: ambiguous). columns: None puts each frame's IDs first, sorted, in
    :func:`bucket` slots; a list of IDs gives every frame those columns (ID j in column j).
    Returns (values (F, n, width) (0 where absent), world (F, n, 3), mask (F, n), ids per frame).
    """
    per_frame = []
    for fr in frames:
        seen: dict[int, list] = {}
        for i, v in fr:
            if i is None or int(i) not in led_map:
                continue
            seen.setdefault(int(i), []).append(v)
        per_frame.append({i: v[0] for i, v in seen.items() if len(v) == 1})
    F = len(per_frame)
    n = bucket(max([len(p) for p in per_frame] + [1])) if columns is None else len(columns)
    col = None if columns is None else {int(i): k for k, i in enumerate(columns)}
    vals, world, mask, ids = np.zeros((F, n, width)), np.zeros((F, n, 3)), np.zeros((F, n), bool), []
    for k, p in enumerate(per_frame):
        keys = sorted(p) if col is None else sorted(i for i in p if i in col)
        ids.append(keys)
        for j, i in enumerate(keys):
            s = j if col is None else col[i]
            vals[k, s] = np.asarray(p[i], float)[:width]
            world[k, s] = led_map[i]
            mask[k, s] = True
    return vals, world, mask, ids

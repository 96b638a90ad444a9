"""The batched region measurement (occjax.decode.measure) against a plain per-region reference.

measure_batch stacks all regions and restricts the profile work to the lines and columns some
interior reaches (with padded slabs so the stacked dilation equals the per-region one). The
reference below does each region alone on its whole crop, in the most direct way; both must give
the same profiles.
"""

import math

import cv2
import numpy as np
import pytest

from occjax.decode.measure import VERT_SHRINK, kernel_rows, measure_batch
from occjax.decode.regions import detect_regions, prepare, region_masks
from occjax.testing.stripes import PAPER, Led, render

TR = PAPER["row_time_s"]


def _reference_profile(gray, scale, box, mask, bg, kh, amp, outline, cs):
    """Per-line pixel count and mean (over the shrunk outline's interior, bright-dilated, in the
    mask), every cs-th column."""
    x0, y0, x1, y1 = box
    V = np.where(mask, gray[y0:y1, x0:x1].astype(np.float32) * np.float32(scale), np.float32(bg))
    h, w = V.shape
    V, M = V[:, ::cs], mask[:, ::cs]
    bright = ((V - bg) > np.float32(0.25 * amp)).astype(np.uint8)
    dil = cv2.dilate(bright, np.ones((kh, 1), np.uint8)).astype(bool) & M
    rad = math.sqrt(outline.a * outline.b)
    shrink = min(1.0 + 0.1 * rad, 0.3 * rad)
    sv = min(VERT_SHRINK, shrink)
    A, B, C, D, E, F = outline.__class__(
        outline.cx, outline.cy, outline.a - sv, outline.b - sv, outline.angle_rad, 0.0, 0, "x"
    ).conic
    n = np.zeros(h)
    mean = np.zeros(h)
    for y in range(h):
        bq, cq = B * y + D, C * y * y + E * y + F
        disc = bq * bq - 4 * A * cq
        if disc <= 0:
            continue
        lo = math.ceil((-bq - math.sqrt(disc)) / (2 * A) + (shrink - sv))
        hi = math.floor((-bq + math.sqrt(disc)) / (2 * A) - (shrink - sv))
        cols = np.arange(V.shape[1]) * cs
        sel = (cols >= lo) & (cols <= hi) & dil[y]
        if sel.any():
            n[y] = sel.sum()
            mean[y] = (V[y, sel].astype(np.float64).mean() - bg) / amp
    return n, mean


def _scene(seed, big=False):
    """LEDs on a grid (apart): 2 kHz, 4 kHz and steady, circles and ellipses; odd seeds
    occlude the right third of the first LED."""
    rng = np.random.default_rng(seed)
    small = [(130, 150), (400, 150), (670, 150), (260, 430), (540, 430)]
    centres = [(190, 300), (610, 300)] if big else small
    leds = []
    for k, (cx, cy) in enumerate(centres):
        r = rng.uniform(95, 130) if big else rng.uniform(8, 45)  # big: > 256 px boxes, every 2nd column
        c = (cx + rng.uniform(-5, 5), cy + rng.uniform(-5, 5))
        f = [2000.0, 4000.0, None][k % 3]
        ratio = 1.0 if k % 2 else 0.85
        leds.append(Led(c, r, freq_hz=f, phase=rng.uniform(), axes_ratio=ratio, angle_rad=rng.uniform(0, 3)))
    (cx, cy), r = leds[0].center, leds[0].radius
    occ = [(cx + 0.3 * r, cy - r - 5, cx + r + 5, cy + r + 5)] if seed % 2 else []
    return render(leds=leds, row_time_s=TR, jpeg_quality=80, blur_sigma=1.0, occluders=occ, seed=seed)


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("big", [False, True])
def test_batched_profiles_equal_per_region_reference(seed, big):
    img = _scene(seed, big)
    gray, scale = prepare(img)
    dark = 1 / (2 * 2000 * TR)
    regs = detect_regions(gray, dark, min_led_px=10, scale=scale)
    idx = [k for k in range(len(regs.boxes)) if not regs.cut[k]]
    assert idx, "the scene should have measurable regions"
    kh = kernel_rows(dark)
    masks = region_masks(regs, idx)
    meas = measure_batch(gray, scale, regs.boxes[idx], masks, regs.background, kh)
    checked = 0
    cs = max(1, (max(int(b[2] - b[0]) for b in regs.boxes[idx]) + 2) // 128)  # the batch's column step
    for j, k in enumerate(idx):
        out = meas.outlines[j]
        if out is None:
            continue
        n_ref, mean_ref = _reference_profile(
            gray, scale, regs.boxes[k].tolist(), masks[j], regs.background, kh, meas.amp[j], out, cs
        )
        c = int(meas.n_rows[j])
        rows = np.flatnonzero(n_ref)
        y0 = regs.boxes[k][1]
        np.testing.assert_array_equal(meas.rows[j, :c], rows + y0)
        np.testing.assert_array_equal(meas.weight[j, :c], n_ref[rows])
        np.testing.assert_allclose(meas.profile[j, :c], mean_ref[rows], rtol=0, atol=1e-9)
        assert not meas.weight[j, c:].any() and not meas.profile[j, c:].any()
        checked += 1
    assert checked >= 2

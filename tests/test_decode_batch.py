"""Frames decoded together (occjax.decode.frame.decode_frames_p: one measurement stack and one
spectrum per padded length over all frames' regions) give what each frame decoded alone gives.

Random renders (occjax/testing/stripes.py) with LEDs of 6-40 px radius and one of 135 px (a wide one changes the
band profile's column step of its stack), ambient blobs (several size groups per frame), 8- and
16-bit frames in one batch, 2FSOOK and tone schemes, veiling glare (the whole-extent stage)."""

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from occjax.decode import decode_recording
from occjax.decode.frame import FrameParams, decode_frame_p, decode_frames_p
from occjax.io import write_recording
from occjax.testing.stripes import Led, render

TR = 1 / 24000
TONES = (2000.0, 2500.0, 3000.0, 3500.0, 4000.0)


def _frames(seed, n, *, tone=False, big=True, glare=None):
    rng = np.random.default_rng(seed)
    out = []
    for f in range(n):
        leds = []
        for _ in range(int(rng.integers(2, 6))):
            r = float(rng.uniform(6, 40))
            c = (float(rng.uniform(r + 10, 700 - r - 10)), float(rng.uniform(r + 10, 600 - r - 10)))
            if any(math.hypot(c[0] - o.center[0], c[1] - o.center[1]) < r + o.radius + 12 for o in leds):
                continue
            kw = {"freq_hz": float(rng.choice(TONES))} if tone else {"symbols": rng.integers(0, 2, 8)}
            leds.append(Led(c, r, brightness=float(rng.uniform(0.4, 0.9)), phase=float(rng.uniform()), **kw))
        if big and f % 3 == 0:  # > 254 px wide: its stack samples every 2nd column of a line
            kw = {"freq_hz": TONES[0]} if tone else {"symbols": rng.integers(0, 2, 8)}
            leds.append(Led((880.0, 330.0), 135.0, brightness=0.7, **kw))
        blobs = [(float(rng.uniform(0, 1000)), float(rng.uniform(0, 600)), 25.0, 0.3)] if f % 2 else []
        bits = 16 if f % 4 == 1 else 8
        img = render(
            (680, 1040) if big else (600, 800),
            leds,
            t0=f / 20.0,
            row_time_s=TR,
            blobs=blobs,
            bits=bits,
            glare=glare,
            seed=seed * 100 + f,
        )
        out.append(img)
    return out


def _same(a, b, path=()):
    """Equal but for floats, which agree within 1e-9 (relative, absolute below 1)."""
    if isinstance(a, dict):
        assert set(a) == set(b), path
        for k in a:
            _same(a[k], b[k], (*path, k))
    elif isinstance(a, list | tuple):
        assert len(a) == len(b), path
        for i, (u, v) in enumerate(zip(a, b, strict=True)):
            _same(u, v, (*path, i))
    elif isinstance(a, float):
        assert (math.isnan(a) and math.isnan(b)) or abs(a - b) <= 1e-9 * max(1.0, abs(a)), (path, a, b)
    elif isinstance(a, np.ndarray):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12, err_msg=str(path))
    else:
        assert a == b, (path, a, b)


@pytest.mark.parametrize("tone", [False, True])
def test_batched_frames_decode_as_each_alone(tone):
    frames = _frames(3 + tone, 5, tone=tone)
    p = FrameParams(row_time_s=TR, freqs_hz=TONES if tone else (2000.0, 4000.0), scheme="tone" if tone else "2fsook")
    alone = [decode_frame_p(img, p, return_rejected=True) for img in frames]
    together = decode_frames_p(frames, p, return_rejected=True)
    assert sum(len(leds) for leds, _ in alone) >= 12  # (the renders hold LEDs the decoder finds)
    assert any(len(rej) for _, rej in alone)  # ... and rejected regions (blobs)
    _same(together, alone)


def test_batched_frames_with_glare_and_columns_readout():
    frames = _frames(7, 4, tone=True, big=False, glare=(0.3, 6.0, 150.0))
    p = FrameParams(row_time_s=TR, freqs_hz=TONES, scheme="tone")
    alone = [decode_frame_p(img, p, return_rejected=True) for img in frames]
    assert any("halo_px" in str(a) or a[0] for a in alone)
    _same(decode_frames_p(frames, p, return_rejected=True), alone)
    q = FrameParams(row_time_s=TR, freqs_hz=TONES, scheme="tone", readout_axis="cols")
    cols = [np.ascontiguousarray(img.T) for img in frames]
    _same(
        decode_frames_p(cols, q, return_rejected=True), [decode_frame_p(img, q, return_rejected=True) for img in cols]
    )


def test_decode_recording_batches_give_the_same_result(tmp_path):
    frames = _frames(11, 9, big=False)
    meta = {
        "camera": {"width": 800, "height": 600, "row_time_s": TR, "fps": 20.0},
        "modulation": {"scheme": "2fsook"},
        "leds": [{"id": 1, "position_m": [0, 0, 2]}, {"id": 2, "position_m": [0.5, 0, 2]}],
    }
    path = tmp_path / "rec"
    write_recording(path, meta, frames)
    from occjax.io import read_recording

    one = decode_recording(read_recording(path), batch_frames=1).to_dict()
    for b in (4, 16):
        _same(decode_recording(read_recording(path), batch_frames=b).to_dict(), one)
    with pytest.raises(ValueError):
        decode_recording(read_recording(path), batch_frames=0)


PHOTOS = Path(__file__).resolve().parent.parent.parent / "shared" / "real" / "luxapose-chandelier0"


@pytest.mark.skipif(not PHOTOS.is_dir(), reason=f"{PHOTOS} not available")
def test_real_photos_batched_as_alone():
    """The two Luxapose photos (7712x4352 JPEG, read out along columns, large stacks with
    ellipses and lines without light, whose padding the centre covariance's bounds see)."""
    imgs = [cv2.imread(str(p), cv2.IMREAD_UNCHANGED) for p in sorted(PHOTOS.glob("*.jpg"))]
    p = FrameParams(row_time_s=21.035e-6, freqs_hz=(2000.0, 3000.0, 4000.0, 5000.0), scheme="tone", readout_axis="cols")
    alone = [decode_frame_p(img, p, return_rejected=True) for img in imgs]
    assert all(len(leds) >= 4 for leds, _ in alone)
    _same(decode_frames_p(imgs, p, return_rejected=True), alone)


def test_annulus_test_of_many_leds_as_one_by_one():
    """halo.annulus_lit (all of a frame's LEDs at once) answers as halo._annulus_lit per LED, on
    noise about the background (answers of both kinds), LEDs near and across the border."""
    from occjax.decode import halo

    rng = np.random.default_rng(5)
    for dtype, scale in ((np.uint8, 1 / 255.0), (np.uint16, 1 / 65535.0), (np.float32, 1.0)):
        top = np.iinfo(dtype).max if dtype != np.float32 else 1.0
        gray = (rng.uniform(0.1, 0.14, (300, 400)) * top).astype(dtype)
        gray[:, 200:] = (gray[:, 200:] * 1.08).astype(dtype)  # a step: light on some annuli
        K = 300
        centres = np.stack([rng.uniform(-30, 430, K), rng.uniform(-30, 330, K)], axis=1)
        radii = rng.uniform(-1, 40, K)
        bg = 0.12
        got = halo.annulus_lit(gray, scale, centres, radii, bg)
        q = scale / math.sqrt(12.0) if dtype != np.float32 else 1e-4
        want = []
        for (cx, cy), R in zip(centres, radii, strict=True):
            d = max(5.0, 0.2 * R)
            ann = d + max(4.0, 0.25 * R)
            want.append(R > 0 and halo._annulus_lit(gray, scale, cx, cy, R + d, R + ann, bg, q))
        np.testing.assert_array_equal(got, want)
        assert 20 < got.sum() < K - 20


def test_reused_frame_buffers_leave_earlier_results_alone():
    """decode_frames_p writes oriented (transposed) frames into this thread's buffers: a later
    batch overwrites them, and the earlier batch's results must not change (nothing aliases
    them); a fresh decode of the same frames gives the same."""
    frames = [np.ascontiguousarray(img.T) for img in _frames(13, 4, big=False)]
    p = FrameParams(row_time_s=TR, readout_axis="cols")
    import copy

    first = decode_frames_p(frames[:2], p, return_rejected=True)
    kept = copy.deepcopy(first)
    decode_frames_p(frames[2:], p, return_rejected=True)  # (the same buffers, other pixels)
    _same(first, kept)
    assert sum(len(leds) for leds, _ in first) >= 3
    _same(decode_frames_p(frames[:2], p, return_rejected=True), kept)


KEEP_HEAP_CHILD = r"""
import resource, sys
import numpy as np
from occjax.decode import heap
from occjax.decode.frame import FrameParams, decode_frames_p
from occjax.io import read_recording
rec = read_recording(sys.argv[1])
frames = [np.array(img) for _, img in rec.iter_frames()][:32]
p = FrameParams(row_time_s=rec.row_time_s, readout_axis=rec.readout_axis)
f0 = 0
for rnd in range(3):  # (the first pass grows the heap to its size)
    if rnd == 1:
        f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for i in range(0, len(frames), 16):
        decode_frames_p(frames[i : i + 16], p, True)
print(heap.keep_heap(), (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0) / (2 * len(frames)))
"""


def test_kept_heap_batches_do_not_page_fault():
    """With heap.keep_heap (decode_frames_p sets it) a batch's temporaries reuse the pages of the
    previous batch's: minor page faults per frame in steady state stay near 0 (without it each
    batch's stacks are mapped afresh: ~140 per frame of datasets/default in batches of 16)."""
    import os
    import subprocess
    import sys

    default = Path(__file__).resolve().parent.parent / "datasets" / "default"
    res = {}
    for keep in ("1", "0"):
        env = {**os.environ, "OCCJAX_KEEP_HEAP": keep}
        env.pop("MALLOC_MMAP_THRESHOLD_", None), env.pop("MALLOC_TRIM_THRESHOLD_", None)
        out = subprocess.run(
            [sys.executable, "-c", KEEP_HEAP_CHILD, str(default)], capture_output=True, text=True, check=True, env=env
        ).stdout.split()
        res[keep] = (out[0] == "True", float(out[1]))
    if not res["1"][0]:
        pytest.skip("no glibc mallopt here")
    assert res["0"][0] is False
    assert res["1"][1] < 5.0 < res["0"][1], res

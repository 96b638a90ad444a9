"""The compiled centre covariance (occjax.decode.covariance_jit) against the NumPy reference
(``covariance._centre_covariance_np``) on the inputs the decoder gives it for random scenes of
the independent renderer occjax/testing/stripes.py: circles and tilted ellipses in one batch,
quantised and float frames, every switch of the covariance, and padding to other buckets."""

import numpy as np
import pytest

from occjax.decode import covariance
from occjax.decode.measure import kernel_rows, measure_batch
from occjax.decode.regions import detect_regions, region_masks
from occjax.testing.stripes import PAPER, Led, render

TR = PAPER["row_time_s"]


def _captured(img, scale=1 / 255):
    """The (args, kwargs) of every centre_covariance call while measuring the frame's regions."""
    calls = []
    orig = covariance.centre_covariance

    def spy(*a, **k):
        calls.append((a, k))
        return orig(*a, **k)

    covariance.centre_covariance = spy
    try:
        regs = detect_regions(img, 5.0, min_led_px=10, scale=scale)
        masks = region_masks(regs, range(len(regs.boxes)))
        measure_batch(img, scale, regs.boxes, masks, regs.background, kernel_rows(5.0))
    finally:
        covariance.centre_covariance = orig
    assert calls
    return calls


def _scene(seed):
    rng = np.random.default_rng(seed)
    leds = []
    for i, (x, y) in enumerate([(150, 150), (400, 150), (650, 160), (160, 430), (420, 440), (660, 450)]):
        tilt = i % 3 == 0
        leds.append(
            Led(
                (x + rng.uniform(-9, 9), y + rng.uniform(-9, 9)),
                float(rng.uniform(14, 60)),
                brightness=float(rng.uniform(0.3, 1.1)),
                freq_hz=float(rng.choice([2000.0, 4000.0])) if i % 4 else None,
                phase=float(rng.uniform()),
                axes_ratio=float(rng.uniform(0.6, 0.8)) if tilt else 1.0,
                angle_rad=float(rng.uniform(0, np.pi)),
            )
        )
    bits = 8 if seed % 2 == 0 else 16
    img = render(
        leds=leds,
        row_time_s=TR,
        blur_sigma=float(rng.uniform(0.7, 1.8)),
        full_well=float(rng.choice([500.0, 3000.0])),
        bits=bits,
        seed=seed,
    )
    return img, (1 / 255 if bits == 8 else 1 / 65535)


def _compare(calls, **kw):
    n = 0
    for a, k in calls:
        with pytest.MonkeyPatch.context() as m:
            m.setattr(covariance, "COMPILED", True)
            S, shift = covariance.centre_covariance(*a, **k, **kw)
        Sr, shr = covariance._centre_covariance_np(*a, **k, **kw)
        assert S.shape == Sr.shape and shift.shape == shr.shape
        assert np.array_equal(np.isnan(S), np.isnan(Sr))
        f = np.isfinite(Sr)
        scale = np.abs(Sr[f]).max(initial=1e-300)
        np.testing.assert_allclose(S[f], Sr[f], rtol=1e-9, atol=1e-9 * scale)
        np.testing.assert_allclose(shift, shr, rtol=0, atol=1e-9)
        n += int(f.all(axis=(1, 2)).sum())
    return n


@pytest.fixture(scope="module")
def mixed_calls():
    """A random 8-bit scene with circles and tilted ellipses in one batch."""
    calls = _captured(*_scene(0))
    assert any(o is not None and o.kind == "ellipse" for a, _ in calls for o in a[4])
    return calls


def test_compiled_covariance_equals_the_reference(mixed_calls):
    assert _compare(mixed_calls) >= 4
    assert _compare(mixed_calls, correct=False) >= 4


@pytest.mark.slow
def test_compiled_covariance_follows_the_switches(monkeypatch, mixed_calls):
    calls = mixed_calls[:1]
    for name, value in [("LOCAL_COHERENCE", True), ("ELLIPTICITY_TERM", False)]:
        with monkeypatch.context() as m:
            m.setattr(covariance, name, value)
            assert _compare(calls) >= 4


def test_compiled_covariance_circles_only_and_padding():
    """A 16-bit frame (no quantisation term) with circles only (the program without ellipse
    columns), one region and many (other buckets): the same as the reference; a region without an
    outline stays NaN in both."""
    leds = [Led((120 + 90 * i, 160 + 40 * (i % 3)), 20.0 + 3 * i, freq_hz=2000.0 * (1 + i % 2)) for i in range(7)]
    img = render(leds=leds, row_time_s=TR, blur_sigma=1.0, full_well=2000.0, bits=16, seed=11)
    calls = _captured(img, 1 / 65535)
    assert all(o is None or o.kind == "circle" for a, _ in calls for o in a[4])
    assert _compare(calls) >= 6
    (a, k) = calls[0]
    V, bg, Fe, Wt, outlines, level, lsb = a
    one = (V[:1], bg, Fe[:1], Wt[:1], outlines[:1], level[:1], lsb)
    assert _compare([(one, {})]) == 1
    none = (V[:2], bg, Fe[:2], Wt[:2], [None, outlines[1]], level[:2], lsb)
    with pytest.MonkeyPatch.context() as m:
        m.setattr(covariance, "COMPILED", True)
        S, shift = covariance.centre_covariance(*none)
    assert np.isnan(S[0]).all() and (shift[0] == 0).all() and np.isfinite(S[1]).all()

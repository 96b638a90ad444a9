"""Single-frame decoding against the independent stripe renderer (occjax/testing/stripes.py)."""

import zlib

import cv2
import numpy as np
import pytest

from occjax.decode import decode_frame
from occjax.decode.frequency import frequency_grid, ls_spectrum, pad_batch, peak_frequency
from occjax.testing.stripes import PAPER, Led, render

TR = PAPER["row_time_s"]


def _match(leds, truth_xy, tol=3.0):
    """Decoded LED nearest each truth centre (None if farther than tol px)."""
    out = []
    for x, y in truth_xy:
        d = [np.hypot(o["center_px"][0] - x, o["center_px"][1] - y) for o in leds]
        out.append(leds[int(np.argmin(d))] if d and min(d) < tol else None)
    return out


CASES = [
    # (name, render kwargs, led radius)
    ("clean", {}, 25),
    ("small", {}, 10),
    ("large", {}, 60),
    ("jpeg70", {"jpeg_quality": 70}, 25),
    ("motion3px", {"motion_px": 3.0, "motion_angle_rad": 0.4}, 25),
    ("blur2", {"blur_sigma": 2.0}, 25),
    ("colour16", {"colour": True, "bits": 16}, 25),
    ("cols", {"readout": "cols"}, 25),
    ("noisy", {"full_well": 300.0, "read_noise": 0.02}, 25),
]


@pytest.mark.parametrize("name,kw,r", CASES, ids=[c[0] for c in CASES])
@pytest.mark.parametrize("symbol", [0, 1])
def test_symbol_frequency_centre(name, kw, r, symbol):
    rng = np.random.default_rng(zlib.crc32(f"{name}-{symbol}".encode()))
    f = (2000.0, 4000.0)[symbol]
    truth = [(180 + rng.uniform(0, 1), 160 + rng.uniform(0, 1)), (560 + rng.uniform(0, 1), 380 + rng.uniform(0, 1))]
    leds = [Led(c, r, freq_hz=f, phase=rng.uniform()) for c in truth]
    leds.append(Led((400, 480), 20))  # unmodulated illumination LED
    img = render(leds=leds, row_time_s=TR, blobs=[(700, 100, 25, 0.3)], seed=int(rng.integers(1 << 30)), **kw)
    out = decode_frame(img, TR, readout_axis=kw.get("readout", "rows"))
    assert len(out) == 2, out  # the steady LED and the ambient blob are rejected
    for o, (x, y) in zip(_match(out, truth), truth, strict=True):
        assert o is not None
        assert o["symbol"] == symbol and o["confidence"] > 0.99 and not o["boundary"]
        assert abs(o["freq_hz"] / f - 1) < 0.05
        err = np.hypot(o["center_px"][0] - x, o["center_px"][1] - y)
        assert err < (0.6 if "motion" not in name else 1.0), err
        assert abs(o["radius_px"] - r) < 1.0 + 0.5 * kw.get("motion_px", 0)


def test_empty_frame_and_flat_frame():
    assert decode_frame(np.zeros((600, 800), np.uint8), TR) == []
    img = render(leds=[Led((400, 300), 40)], row_time_s=TR, blobs=[(100, 100, 30, 0.5)])
    assert decode_frame(img, TR) == []


def test_border_cut_rejected():
    img = render(leds=[Led((10, 300), 30, freq_hz=2000.0), Led((400, 300), 25, freq_hz=2000.0)], row_time_s=TR)
    leds, rej = decode_frame(img, TR, return_rejected=True)
    assert len(leds) == 1 and abs(leds[0]["center_px"][0] - 400) < 1
    assert any("border" in r["reason"] for r in rej)


@pytest.mark.parametrize("side", ["left", "right", "bottom"])
def test_partial_occlusion_centre(side):
    cx, cy, r = 400.3, 300.6, 30
    box = {
        "left": (0, 0, cx - 0.6 * r, 600),
        "right": (cx + 0.6 * r, 0, 800, 600),
        "bottom": (0, cy + 0.6 * r, 800, 600),
    }[side]
    img = render(leds=[Led((cx, cy), r, freq_hz=4000.0)], row_time_s=TR, occluders=[box], seed=3)
    out = decode_frame(img, TR)
    assert len(out) == 1
    o = out[0]
    assert o["symbol"] == 1
    assert np.hypot(o["center_px"][0] - cx, o["center_px"][1] - cy) < 1.0
    assert abs(o["radius_px"] - r) < 1.0


@pytest.mark.parametrize("before,after", [(0, 1), (1, 0)])
@pytest.mark.parametrize("frac", [0.35, 0.5, 0.65])
def test_symbol_boundary_detected(before, after, frac):
    cx, cy, r = 400, 300, 35
    t_change = (cy - r + frac * 2 * r) * TR  # the symbol changes while these rows are read
    led = Led((cx, cy), r, symbols=np.array([before, after]), symbol_rate_hz=1.0, tau_s=t_change - 1.0, phase=0.2)
    out = decode_frame(render(leds=[led], row_time_s=TR, seed=7), TR)
    assert len(out) == 1
    o = out[0]
    assert o["boundary"] and o["symbol"] is None
    assert (o["split"]["before"], o["split"]["after"]) == (before, after)
    assert abs(o["split"]["line"] - (cy - r + frac * 2 * r)) < 4


@pytest.mark.parametrize("f_hz", [2000.0, 4000.0])
def test_no_false_boundaries_high_snr_tone_curve(f_hz):
    """A gamma tone curve gives f0 bands a 2 f0 = f1 harmonic; 250-line LEDs at high SNR must not
    turn that model mismatch into symbol boundaries."""
    tr = 8e-6
    for k in range(6):
        led = Led((900, 700), 125, freq_hz=f_hz, phase=k / 6)
        img = render((1500, 2000), [led], row_time_s=tr, exposure_s=1.25e-4, gamma=2.2, jpeg_quality=90, seed=k)
        out = decode_frame(img, tr)
        assert len(out) == 1 and not out[0]["boundary"] and out[0]["symbol"] == int(f_hz == 4000.0)


def test_no_false_boundaries():
    rng = np.random.default_rng(5)
    n_false = 0
    for k in range(20):
        f = (2000.0, 4000.0)[k % 2]
        img = render(
            leds=[Led((400, 300), rng.uniform(10, 40), freq_hz=f, phase=rng.uniform())],
            row_time_s=TR,
            jpeg_quality=70,
            seed=k,
        )
        out = decode_frame(img, TR)
        assert len(out) == 1 and out[0]["symbol"] == k % 2
        n_false += out[0]["boundary"]
    assert n_false == 0


@pytest.mark.parametrize("f_hz", [1000.0, 2700.0, 5000.0, 9000.0])
@pytest.mark.parametrize("n_rows", [20, 60])
def test_ls_spectrum_frequency_on_pure_sinusoid(f_hz, n_rows):
    """Noise-free sinusoid with trend: the peak is exact to 1e-3, on any grid offset."""
    tr = 1 / 24000
    nu = f_hz * tr
    y = np.arange(n_rows, dtype=float) + 123
    prof = 0.5 + 0.001 * y + 0.3 * np.cos(2 * np.pi * nu * y + 0.7)
    T, Y, W = pad_batch([(y, prof, np.ones(n_rows))])
    grid = frequency_grid(0.3 * nu, 0.5, n_rows, oversample=2.0)
    nu_hat, rss, rss0, amp, _ = peak_frequency(T, Y, W, grid, refine_passes=2)
    assert abs(nu_hat[0] / nu - 1) < 2e-3
    assert abs(amp[0] - 0.3) < 0.01
    rss_grid, *_ = ls_spectrum(T, Y, W, grid)
    assert rss[0] <= rss_grid.min() + 1e-5 * rss0[0]


def test_high_resolution_large_and_small_leds():
    """2160x3840 colour JPEG, 10 us lines (f0 period 50 lines): a 400 px and an 80 px LED decode; a
    36 px LED holds < 1 f0 period, where f0 and f1 cannot be told apart: erased, never wrong."""
    tr = 1e-5
    leds = [
        Led((1200.4, 900.7), 200, freq_hz=2000.0, phase=0.3),
        Led((3000.2, 1500.6), 40, freq_hz=4000.0, phase=0.6),
        Led((2500.3, 500.2), 18, freq_hz=2000.0, phase=0.1),
    ]
    img = render(
        (2160, 3840), leds, row_time_s=tr, exposure_s=1e-4, blur_sigma=1.5, colour=True, jpeg_quality=80, seed=9
    )
    out = decode_frame(img, tr, min_led_px=20)
    assert len(out) == 3
    for o, led, sym in zip(_match(out, [led.center for led in leds]), leds, (0, 1, None), strict=True):
        assert o is not None and o["symbol"] == sym
        assert np.hypot(o["center_px"][0] - led.center[0], o["center_px"][1] - led.center[1]) < 0.5
        assert abs(o["radius_px"] / led.radius - 1) < 0.03


@pytest.mark.parametrize("shape", ["dome", "hotspot"])
def test_steady_lamp_with_non_uniform_disc_is_not_an_led(shape):
    """A steady lamp whose disc is brighter in the middle (dome, rim at 40 %) or off-centre (hot
    spot) has a smooth line profile; where the LED spans a few f0 periods a low-frequency sinusoid
    follows it well enough to pass the band test, so it used to be reported as an LED (unknown
    symbol, "wrong" band frequency). It must be rejected, while an OCC LED with the same disc still
    decodes (the smooth-profile test only runs far from the subcarriers)."""
    r = 16.0  # 32 lines = 1.3 ms = 2.7 periods of f0
    steady, occ = Led((250.3, 300.6), r), Led((560.2, 310.4), r, freq_hz=2000.0, phase=0.2)
    img = render(leds=[steady, occ], row_time_s=TR, blur_sigma=1.0, seed=4).astype(np.float64)
    yy, xx = np.mgrid[0:600, 0:800]
    for led in (steady, occ):
        (cx, cy), (hx, hy) = led.center, (0.3 * r, -0.25 * r) if shape == "hotspot" else (0.0, 0.0)
        rho2 = ((xx - cx - hx) ** 2 + (yy - cy - hy) ** 2) / r**2
        near = (xx - cx) ** 2 + (yy - cy) ** 2 < (r + 4) ** 2
        img = np.where(near, img * np.clip(1 - 0.6 * rho2, 0.28, 1), img)
    ok, buf = cv2.imencode(".jpg", np.clip(img, 0, 255).astype(np.uint8), [cv2.IMWRITE_JPEG_QUALITY, 85])
    out, rej = decode_frame(cv2.imdecode(buf, cv2.IMREAD_UNCHANGED), TR, return_rejected=True)
    assert len(out) == 1
    # edges at a low fraction of the line level sit on the rim (half-level contours of such discs
    # are not circles); an off-centre hot spot still tilts the rim's blurred edge steps left/right
    tol = 0.5 if shape == "dome" else 1.0
    assert np.hypot(out[0]["center_px"][0] - occ.center[0], out[0]["center_px"][1] - occ.center[1]) < tol
    assert out[0]["symbol"] == 0
    assert any("smooth brightness profile" in x["reason"] for x in rej)


@pytest.mark.parametrize("seed", [24010, 24014])
def test_led_near_dim_blobs_is_not_moved_onto_the_blob(seed):
    """Robustness sweep regression (scripts/decode_robustness.py, 6 LEDs + 3 dim ambient blobs,
    1920x1080): the low-threshold rim refit must not put a region's outline on a blob's tail
    around an LED (it reported the LED's symbol at the blob's centre, 90 px off)."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "scripts"))
    import decode_robustness as rob

    img, truth, kw, _ = rob.scene(dict(rob.BASE, n_leds=6, blobs=3, blob_peak=0.1), seed)
    kw = dict(kw)
    out = decode_frame(img, kw.pop("row_time_s"), **kw)
    true_xy = [t["center"] for t in truth["leds"]]
    for o in out:
        assert min(np.hypot(o["center_px"][0] - x, o["center_px"][1] - y) for x, y in true_xy) < 1.0
    assert len(out) == len(true_xy)


def test_short_record_with_two_subcarriers_is_erased_not_misread():
    """Robustness sweep reproducer: a 36-line LED with f1 over its top 21 lines and f0 below is too
    short for the boundary test (each part needs 3/4 of an f0 period); one sinusoid fitted it at
    2466 Hz and called it f0 at confidence 1.0. It must be erased (truth at the centre line: f1)."""
    tr, shape = 20e-3 / 1080, (1080, 1920)
    led = Led(
        (934.569, 203.116),
        18.047,
        symbols=np.r_[np.ones(83, int), 0],
        symbol_rate_hz=30,
        tau_s=-0.029446,
        phase=0.108375,
    )
    out = decode_frame(render(shape, [led], t0=82 / 30, row_time_s=tr, full_well=1e9, read_noise=0), tr)
    assert len(out) == 1 and out[0]["symbol"] in (None, 1)


def _ls_spectrum_direct(T, Y, W, nu):
    """ls_spectrum written out with fresh arrays (its formulation before the reused buffers)."""
    from occjax.decode.frequency import _cos_sin, spectrum_setup

    base, rss0, n_rows = spectrum_setup(T, W, Y)
    c, s = _cos_sin((nu[None, :, None] if nu.ndim == 1 else nu[:, :, None]) * T[:, None, :])
    wc, ws = c * W[:, None, :], s * W[:, None, :]
    pc, ps = np.matmul(wc, base), np.matmul(ws, base)
    S00 = np.einsum("kgl,kgl->kg", wc, c) - pc[..., 0] ** 2 - pc[..., 1] ** 2
    S11 = np.einsum("kgl,kgl->kg", ws, s) - ps[..., 0] ** 2 - ps[..., 1] ** 2
    S01 = np.einsum("kgl,kgl->kg", wc, s) - pc[..., 0] * ps[..., 0] - pc[..., 1] * ps[..., 1]
    t = 1e-9 * (S00 + S11) + 1e-30
    S00, S11 = S00 + t, S11 + t
    dS = S00 * S11 - S01 * S01
    g0, g1 = pc[..., 2], ps[..., 2]
    bc, bs = (S11 * g0 - S01 * g1) / dS, (S00 * g1 - S01 * g0) / dS
    return np.maximum(rss0 - (g0 * bc + g1 * bs), 0.0), rss0[:, 0], np.hypot(bc, bs), n_rows


def test_ls_spectrum_reused_buffers_change_nothing():
    """ls_spectrum's per-thread scratch: the same numbers as the direct formulation for grids of
    several sizes called in turn (a smaller call after a larger one, per-region grids), outputs
    that later calls do not overwrite, and the same in another thread."""
    import threading

    rng = np.random.default_rng(3)
    items = [
        (np.arange(n, dtype=float) + 200 + 7 * k, rng.normal(0.5, 0.2, n), rng.uniform(0.5, 1.5, n))
        for k, n in enumerate((30, 54, 41))
    ]
    T, Y, W = pad_batch(items)
    grids = [np.linspace(0.02, 0.45, 150), np.linspace(0.05, 0.2, 7), rng.uniform(0.05, 0.3, (3, 5))]
    kept = []
    for nu in grids + grids[::-1]:
        got = ls_spectrum(T, Y, W, nu)
        want = _ls_spectrum_direct(T, Y, W, nu)
        for a, b in zip(got, want, strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15)
        kept.append((nu, got))
    for nu, got in kept:  # earlier outputs are untouched by later calls
        for a, b in zip(got, _ls_spectrum_direct(T, Y, W, nu), strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15)
    out = {}
    th = threading.Thread(target=lambda: out.update(r=ls_spectrum(T, Y, W, grids[0])))
    th.start()
    th.join()
    np.testing.assert_allclose(out["r"][0], _ls_spectrum_direct(T, Y, W, grids[0])[0], rtol=1e-12, atol=1e-15)

"""The decoder's per-LED centre covariance (``center_cov_px2``, occjax.decode.covariance) against
truth from the independent renderer occjax/testing/stripes.py (not occjax.sim): coverage of the centre
errors, scaling with noise / radius / blur, rotation, orientation and the output format."""

import json
import math

import numpy as np
import pytest

from occjax.decode import decode_frame
from occjax.decode.measure import kernel_rows, measure_batch
from occjax.decode.regions import detect_regions, prepare, region_masks
from occjax.testing.stripes import PAPER, Led, render

TR = PAPER["row_time_s"]
CHI2_2_95 = -2 * math.log(0.05)  # 5.99


def _grid_leds(rng, radius, n=(3, 2), shape=(600, 800), **kw):
    h, w = shape
    xs = np.linspace(0.5 * w / n[0], w - 0.5 * w / n[0], n[0])
    ys = np.linspace(0.5 * h / n[1], h - 0.5 * h / n[1], n[1])
    return [
        Led(
            (x + rng.uniform(-8, 8), y + rng.uniform(-8, 8)),
            radius * rng.uniform(0.9, 1.1),
            freq_hz=float(rng.choice([2000.0, 4000.0])),
            phase=rng.uniform(),
            **kw,
        )
        for x in xs
        for y in ys
    ]


def _errors(img, leds, readout="rows"):
    """(centre errors (n, 2), covariances (n, 2, 2)) of the decoded LEDs matched to ``leds``."""
    out = decode_frame(img, TR, readout_axis=readout, min_led_px=10)
    E, S = [], []
    for d in out:
        c = np.array(d["center_px"])
        t = min(leds, key=lambda led: np.hypot(*(np.array(led.center) - c)))
        if np.hypot(*(np.array(t.center) - c)) < 3:
            E.append(c - t.center)
            S.append(d["center_cov_px2"])
    return np.array(E), np.array(S)


@pytest.fixture(scope="session")
def coverage_sample():
    """~48 LEDs (8 frames x 6) with varied radius, blur, noise, tone curve, JPEG, vignetting-free:
    conditions the covariance was not designed on (other seeds and row time than its study)."""
    E, S = [], []
    for seed in range(8):
        rng = np.random.default_rng(9100 + seed)
        radius = float(rng.uniform(16, 45))
        leds = _grid_leds(rng, radius, brightness=float(rng.uniform(0.3, 1.2)))
        img = render(
            leds=leds,
            row_time_s=TR * 1.3,
            blur_sigma=float(rng.uniform(0.7, 1.6)),
            full_well=float(rng.choice([500.0, 3000.0])),
            gamma=[None, 2.2][seed % 2],
            jpeg_quality=[None, 85][(seed // 2) % 2],
            seed=seed,
        )
        e, s = _errors(img, leds)
        E.append(e)
        S.append(s)
    return np.concatenate(E), np.concatenate(S)


def test_covariance_covers_centre_errors(coverage_sample):
    """d^2 = e^T S^-1 e is chi-square(2) if S is honest: 95 % of LEDs below 5.99. With n ~ 48 the
    binomial standard error is 0.03; the band [0.85, 1] is 3 of them below 0.95 (a covariance 2x too
    small in sigma covers ~50 %). And not far too large: median |e| / sqrt(tr S / 2) is 1.18 for
    chi-square(2); [0.55, 2.2] rejects sigma 2x too large or too small."""
    E, S = coverage_sample
    assert len(E) >= 40
    assert np.isfinite(S).all()
    d2 = np.einsum("ki,kij,kj->k", E, np.linalg.inv(S), E)
    cov = np.mean(d2 <= CHI2_2_95)
    ratio = np.median(np.hypot(E[:, 0], E[:, 1]) / np.sqrt(np.trace(S, axis1=1, axis2=2) / 2))
    assert 0.85 <= cov <= 1.0, (cov, ratio)
    assert 0.55 <= ratio <= 2.2, (cov, ratio)


def test_covariance_symmetric_positive_definite(coverage_sample):
    _, S = coverage_sample
    np.testing.assert_allclose(S, S.transpose(0, 2, 1), rtol=0, atol=1e-15)
    assert (np.linalg.eigvalsh(S) > 0).all()


def _median_sigma(radius, *, read_noise, blur=1.0, seeds=range(3), steady=False):
    """Median (sigma_x, sigma_y) px over the LEDs of a few noisy 16-bit renders (noise-dominated:
    no quantisation, few photo-electrons' worth of read noise)."""
    sx, sy = [], []
    for seed in seeds:
        rng = np.random.default_rng(seed)
        leds = _grid_leds(rng, radius, brightness=0.6)
        img = render(
            leds=leds, row_time_s=TR, blur_sigma=blur, full_well=1e7, read_noise=read_noise, bits=16, seed=seed
        )
        _, S = _errors(img, leds)
        sx += list(np.sqrt(S[:, 0, 0]))
        sy += list(np.sqrt(S[:, 1, 1]))
    return np.median(sx), np.median(sy)


def test_sigma_doubles_with_the_noise():
    """Pixel-noise-dominated LEDs: the edge positions' noise is read noise / edge slope, so sigma
    is proportional to the noise (x: no band term; y shares the floor and band terms)."""
    lo = _median_sigma(30, read_noise=0.02)
    hi = _median_sigma(30, read_noise=0.04)
    assert 1.7 <= hi[0] / lo[0] <= 2.3, (lo, hi)
    assert 1.4 <= hi[1] / lo[1] <= 2.3, (lo, hi)


def test_sigma_falls_with_the_radius():
    """About 4 r edge points (two per line), each with the same noise: sigma ~ 1 / sqrt(r);
    r 18 -> 72 px: x 2 expected."""
    small = _median_sigma(18, read_noise=0.03)
    big = _median_sigma(72, read_noise=0.03)
    assert 1.5 <= small[0] / big[0] <= 2.7, (small, big)


def test_sigma_grows_with_the_blur():
    """The edge slope is level / (sqrt(2 pi) sigma_e): a blurrier edge is noisier, sigma ~ sigma_e
    (blur 0.8 -> 2.0 px: sigma_e 0.85 -> 2.0, x2.4); along the readout axis the band term grows as
    sigma_v^2 on top."""
    sharp = _median_sigma(30, read_noise=0.03, blur=0.8)
    soft = _median_sigma(30, read_noise=0.03, blur=2.0)
    assert 1.6 <= soft[0] / sharp[0] <= 3.2, (sharp, soft)
    assert soft[1] / sharp[1] >= soft[0] / sharp[0] * 0.9, (sharp, soft)


def _measured(img):
    """[(outline, centre (x, y) px, covariance)] of every region through measure_batch (steady
    LEDs included: the band test comes later)."""
    gray, sc = prepare(img)
    dark = 1 / (2 * 2000 * TR)
    regs = detect_regions(gray, dark, min_led_px=10, scale=sc)
    idx = [k for k in range(len(regs.boxes)) if not regs.cut[k]]
    m = measure_batch(gray, sc, regs.boxes[idx], region_masks(regs, idx), regs.background, kernel_rows(dark))
    out = []
    for o, S, box in zip(m.outlines, m.center_cov, regs.boxes[idx], strict=True):
        if o is not None:
            out.append((o, np.array([o.cx + box[0], o.cy + box[1]]), S))
    return out


def test_tilted_disc_ellipse_covariance_covers_its_errors():
    """A steady elliptical LED (b/a = 0.75) at two orientations, 2 x 16 noise draws: the outline is
    an ellipse (cv2.fitEllipseDirect, whose algebraic fit is off the geometric optimum by up to
    ~0.2 px on a row-sampled outline: covered as a bias) and the covariance must cover the errors
    about the true centre at both orientations."""
    E, S = [], []
    for angle in (0.2, 1.77):
        for seed in range(16):
            leds = [Led((400.3, 300.6), 60.0, brightness=0.7, axes_ratio=0.75, angle_rad=angle)]
            img = render(leds=leds, row_time_s=TR, blur_sigma=1.0, full_well=1e7, read_noise=0.03, bits=16, seed=seed)
            ((o, c, cov),) = _measured(img)
            assert o.kind == "ellipse"
            E.append(c - leds[0].center)
            S.append(cov)
    E, S = np.array(E), np.array(S)
    d2 = np.einsum("ki,kij,kj->k", E, np.linalg.inv(S), E)
    ratio = np.median(np.hypot(E[:, 0], E[:, 1]) / np.sqrt(np.trace(S, axis1=1, axis2=2) / 2))
    assert np.mean(d2 <= CHI2_2_95) >= 0.85, d2
    assert 0.45 <= ratio <= 2.2, ratio


def test_half_turn_leaves_the_covariance():
    """Rotating the frame by 180 deg maps every edge point to its mirror image (the readout runs
    backwards: the bands' phase pattern is mirrored too); the centre covariance is a tensor,
    R S R^T with R = -I: the same matrix, up to the pixel sampling of the local level."""
    rng = np.random.default_rng(11)
    leds = _grid_leds(rng, 28)
    img = render(leds=leds, row_time_s=TR, blur_sigma=1.2, seed=11)
    h, w = img.shape
    a = decode_frame(img, TR, min_led_px=10)
    b = decode_frame(np.ascontiguousarray(img[::-1, ::-1]), TR, min_led_px=10)
    assert len(a) == len(b) >= 4
    for d in a:
        x, y = d["center_px"]
        m = min(b, key=lambda o: math.hypot(o["center_px"][0] - (w - 1 - x), o["center_px"][1] - (h - 1 - y)))
        assert math.hypot(m["center_px"][0] - (w - 1 - x), m["center_px"][1] - (h - 1 - y)) < 1e-6
        S, Sm = np.array(d["center_cov_px2"]), np.array(m["center_cov_px2"])
        assert np.linalg.norm(S - Sm) <= 0.1 * np.linalg.norm(S), (S, Sm)


def test_column_readout_transposes_the_covariance():
    """The decoder works on the transposed frame for readout_axis='cols': the same scene rendered
    with column read-out gives the covariance with x and y exchanged, exactly."""
    rng = np.random.default_rng(5)
    leds = _grid_leds(rng, 30)
    img = render(leds=leds, row_time_s=TR, seed=5)
    rows = decode_frame(img, TR, min_led_px=10)
    cols = decode_frame(np.ascontiguousarray(img.T), TR, readout_axis="cols", min_led_px=10)
    assert len(rows) == len(cols) >= 4
    key = lambda d: tuple(np.round(d["center_px"], 6))  # noqa: E731
    by_c = {key({"center_px": d["center_px"][::-1]}): d for d in cols}
    for d in rows:
        S = np.array(d["center_cov_px2"])
        St = np.array(by_c[key(d)]["center_cov_px2"])
        np.testing.assert_allclose(St, S[::-1, ::-1], rtol=1e-9, atol=1e-15)


def test_decode_json_carries_the_covariance():
    rng = np.random.default_rng(2)
    leds = _grid_leds(rng, 25)
    out = decode_frame(render(leds=leds, row_time_s=TR, seed=2), TR, min_led_px=10)
    assert out
    doc = json.loads(json.dumps(out))
    for d in doc:
        S = np.array(d["center_cov_px2"])
        assert S.shape == (2, 2) and np.isfinite(S).all()


def _slightly_elliptic_banded_discs():
    """Errors (n, 2) px and covariances (n, 2, 2) of the decoded centres of discs just round enough
    to stay circles (b/a = 0.974 > the ellipse test's 0.97; a tilted LED) with dark bands, gamma
    2.2 and JPEG 92 (independent-720p's LEDs: 51 px), 8 renders of 4 discs."""
    E, S = [], []
    for seed in range(8):
        rng = np.random.default_rng(seed)
        leds = [
            Led((200.3 + rng.uniform(-2, 2) + x, 200.6 + rng.uniform(-2, 2) + y), 51.0, brightness=0.7,
                axes_ratio=0.974, angle_rad=rng.uniform(0, np.pi), freq_hz=2000.0, phase=rng.uniform())
            for x in (0, 400) for y in (0, 250)
        ]  # fmt: skip
        img = render(leds=leds, row_time_s=20e-6, exposure_s=1 / 6000, gamma=2.2, jpeg_quality=92, seed=seed)
        out = decode_frame(img, 20e-6)
        for d in out:
            c = np.array(d["center_px"])
            t = min(leds, key=lambda led: np.hypot(*(np.array(led.center) - c)))
            E.append(c - t.center)
            S.append(d["center_cov_px2"])
    return np.array(E), np.array(S)


def test_slightly_elliptic_banded_disc_is_covered(monkeypatch):
    """A slightly elliptic disc kept a circle: the circle fit's residuals hold the outline's
    cos 2 phi, its trimming then keeps the lines near the circle and the circle's centre moves by
    up to ~1 px with a residual rms of 0.15 px. The ellipticity term (fitted 2nd harmonic) predicts
    that move through the sampled lines, b_h: it is subtracted from the centre
    (``ELLIPTICITY_CORRECTION``) and the covariance holds its noise. Without the correction the
    centres are off by up to > 0.5 px (covered only through b_h b_h^T); with it the rms error
    falls > 2x and the covariance still covers (before the ellipticity term d^2 reached ~1000)."""
    from occjax.decode import covariance

    monkeypatch.setattr(covariance, "ELLIPTICITY_CORRECTION", False)
    E0, S0 = _slightly_elliptic_banded_discs()
    monkeypatch.setattr(covariance, "ELLIPTICITY_CORRECTION", True)
    E, S = _slightly_elliptic_banded_discs()
    assert len(E) == len(E0) >= 28
    assert np.hypot(E0[:, 0], E0[:, 1]).max() > 0.5  # the case bites: some centres are off by > 0.5 px
    rms = lambda e: np.sqrt(np.mean(np.sum(e * e, 1)))  # noqa: E731
    assert rms(E) < 0.5 * rms(E0), (rms(E), rms(E0))
    for e, s in ((E0, S0), (E, S)):
        d2 = np.einsum("ki,kij,kj->k", e, np.linalg.inv(s), e)
        assert d2.max() < 13.8, np.sort(d2)[-5:]  # none beyond the 99.9 % point
        assert 0.3 <= d2.mean() / 2 <= 2.0, d2.mean() / 2
    print("rms", rms(E0), "->", rms(E))


def test_quantised_edges_give_a_finite_floor():
    """8-bit frames: two quantised samples around a crossing can be equal, so the quantisation
    term LSB^2 / 12 / slope^2 must use the edge model's slope (level pdf / sigma_e), not the
    sampled difference (which gave a covariance of 1e14 px^2 on one of these LEDs)."""
    sig = []
    for seed in range(3):
        rng = np.random.default_rng(seed + 100)
        leds = [
            Led((x + rng.uniform(-3, 3), y + rng.uniform(-3, 3)), 45 * rng.uniform(0.95, 1.05), brightness=0.6,
                freq_hz=float(rng.choice([2000.0, 4000.0])), phase=rng.uniform())
            for x in (150, 400, 650) for y in (170, 430)
        ]  # fmt: skip
        img = render(leds=leds, row_time_s=TR, blur_sigma=1.8, full_well=2000.0, read_noise=0.004, seed=seed)
        _, S = _errors(img, leds)
        sig += list(np.sqrt(np.trace(S, axis1=1, axis2=2) / 2))
    assert len(sig) >= 15
    assert max(sig) < 0.2, sorted(sig)[-3:]


def test_level_gradient_bound_sees_only_the_chords(monkeypatch):
    """The local-level correction's gradient g is bounded by |g| (x_R - x_L) <= 1/2 on the chords
    it is fitted on. Lines without edge points (dark bands, a batched stack's padding, whose right
    edge is the stack's last column) are no chords: appending such lines must change neither the
    shift nor the covariance. A steep pedestal (an ambient blob beside the LED) puts g beyond the
    bound; with the bound over every line (before) the padded region's shift was 1.8 px off."""
    from occjax.decode import covariance

    calls = []
    orig = covariance.centre_covariance
    monkeypatch.setattr(covariance, "centre_covariance", lambda *a, **k: calls.append((a, k)) or orig(*a, **k))
    img = render(
        leds=[Led((300.0, 300.0), 22.0, brightness=0.45, freq_hz=2000.0)], blobs=[(262.0, 300.0, 14.0, 1.0)],
        row_time_s=TR, blur_sigma=1.2, seed=1,
    )  # fmt: skip
    _measured(img)
    assert calls
    for (V, bg, Fe, Wt, outlines, level, lsb), kw in calls:
        K, H, W = V.shape
        He, P = Wt.shape[1] // 2, 6
        S, shift = orig(V, bg, Fe, Wt, outlines, level, lsb, **kw)
        assert np.abs(shift).max() > 1.0  # the bound bites: g at the bound moves the centre > 1 px
        V2 = np.concatenate([V, np.full((K, P, W), bg, V.dtype)], 1)
        y = np.broadcast_to(np.arange(H, H + P, dtype=Fe.dtype), (K, P))
        pad = [np.stack([np.full_like(y, x), y, np.ones_like(y), x * x + y * y], -1) for x in (0.0, W - 3.0)]
        Fe2 = np.concatenate([Fe[:, :He], pad[0], Fe[:, He:], pad[1]], 1)
        z = np.zeros((K, P), Wt.dtype)
        Wt2 = np.concatenate([Wt[:, :He], z, Wt[:, He:], z], 1)
        S2, shift2 = orig(V2, bg, Fe2, Wt2, outlines, np.concatenate([level, np.zeros((K, P))], 1), lsb, **kw)
        np.testing.assert_allclose(shift2, shift, atol=1e-9)
        np.testing.assert_allclose(S2, S, rtol=1e-9, atol=1e-15)

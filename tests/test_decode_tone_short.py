"""Tone IDs on short band records: the band-profile likelihood (occjax.decode.tone.band_loglik)
must not be confidently wrong where a record cannot tell two tones apart, and must keep its power
where it can (occjax/testing/stripes.py renders, a statistical check on pure sinusoids in white noise)."""

import numpy as np
import pytest

from occjax.decode.frequency import frequency_grid, frequency_sigma, ls_spectrum, peak_frequency, residual_lag1
from occjax.decode.tone import DETUNE, band_loglik, hypothesis_grid, track_loglik
from occjax.testing import tone_rig as rig
from occjax.testing.stripes import Led, render

TR = rig.TR_LUMIA


def _labels(tmp_path, radius, seed, **kw):
    """One photo of the 5-tone rig (occjax.testing.tone_rig, render options ``kw``): per LED (true
    index, the frame assignment's label (an ID or None, reported or not), its confidence)."""
    leds = rig.rig_leds(radius, seed)
    img = rig.render_rig(leds, seed, **kw)
    out = []
    for x in rig.decode_rig(img, leds, rig.rig_meta(img), tmp_path, f"l{radius}s{seed}", min_led_px=10):
        o = x["region"]
        if o is None or not o.get("alternatives"):
            out.append((x["true"], None, 1.0))
            continue
        assert o["id"] is None or o["id"] == x["label"]
        out.append((x["true"], x["label"], x["confidence"]))
    return out


def test_blurred_small_discs_confidence_calibrated(tmp_path):
    """Small discs (0.85-1.45 periods of 2 kHz across, 10-17 px) under 3 px of lens blur, where the
    blurred rim is a bump over the whole record that a wrong tone's sinusoid fits (the previous
    decoder: 6 wrong of 80 such LEDs at confidence >= 0.99 on the study's held-out renders):
    among the labels at confidence >= c the wrong ones are within the binomial bound of the
    promised rate 1 - c (99.9 % quantile), c = 0.9, 0.99; on 2.1-period discs the IDs are given."""
    from scipy.stats import binom

    rows = []
    for i, periods in enumerate((0.85, 1.0, 1.2, 1.45)):
        for seed in range(3):
            rows += _labels(tmp_path, periods / (2 * 2000.0 * TR), 1000 + 10 * i + seed, blur_sigma=3.0)
    for c in (0.9, 0.99):
        sel = [(k, lab) for k, lab, conf in rows if lab is not None and conf >= c]
        wrong = sum(lab != k for k, lab in sel)
        assert wrong <= binom.ppf(0.999, max(len(sel), 1), 1 - c), (c, wrong, len(sel), rows)
    long_ = [x for seed in range(2) for x in _labels(tmp_path, 2.1 / (2 * 2000.0 * TR), 1100 + seed, blur_sigma=3.0)]
    assert sum(lab == k and conf >= 0.99 for k, lab, conf in long_) >= 6, long_


def _frame_ids(tmp_path, radius, seed):
    """One photo of the 5-tone rig (its defaults: clipped 1.5x, gamma 2.2, JPEG 90, no glare): per
    LED (true index, decoded ID or None)."""
    leds = rig.rig_leds(radius, seed)
    img = rig.render_rig(leds, seed)
    out = []
    for x in rig.decode_rig(img, leds, rig.rig_meta(img), tmp_path, f"r{radius}s{seed}"):
        assert x["region"] is not None
        assert x["id"] is None or x["confidence"] >= 0.99
        out.append((x["true"], x["id"]))
    return out


def test_short_cores_not_confidently_wrong(tmp_path):
    """Cores of 24-29 lines (1.0-1.2 periods of 2 kHz), where the previous decoder (log-frequency
    model with the white-noise Cramer-Rao sigma) gave 2000 -> 2500 and 2500 -> 3000 Hz at
    confidence 0.999 (4 wrong of these 20 LEDs): no ID is wrong."""
    got = [x for r, s in [(12, 3), (12, 8), (14, 1), (14, 7)] for x in _frame_ids(tmp_path, r, s)]
    assert all(i is None or i == k for k, i in got), got
    # not by giving up: 4 of 20 decided (5 before the residual correlation was taken relative to
    # white noise's, which costs power on these 1.0-1.2-period records and removed 3 of 7 wrong IDs
    # on the held-out renders of scripts/decode_tone_short_study.py --heldout)
    assert sum(i == k for k, i in got) >= 4, got


def test_sub_period_records_not_decided(tmp_path):
    """Records of 17-19 lines, 0.7-0.8 periods of the lowest tone (2 kHz): a sinusoid with less
    than a cycle in view is a smooth shape the envelope can make (tone.MIN_PERIODS): no ID."""
    got = [x for r, s in [(8, 0), (9, 1), (9, 2)] for x in _frame_ids(tmp_path, r, s)]
    assert all(i is None for _, i in got), got


def test_longer_cores_all_right(tmp_path):
    """Cores of 40 lines (1.7 periods of 2 kHz, the real Lumia rig's cores hold 1.6): every ID."""
    for seed in (0, 1):
        assert _frame_ids(tmp_path, 20, seed) == [(k, k) for k in range(5)]


def test_residual_lag1():
    """White line noise about a sinusoid: ~0; the misfit of a sinusoid to a square wave smoothed by
    a 5-line exposure: high."""
    rng = np.random.default_rng(0)
    t = np.arange(200.0)[None, :]
    w = np.ones_like(t)
    y = 0.5 + 0.4 * np.cos(2 * np.pi * 0.05 * t + 0.3) + rng.normal(0, 0.05, t.shape)
    assert abs(residual_lag1(t, y, w, np.array([0.05]))[0]) < 0.15
    sq = np.convolve((np.cos(2 * np.pi * 0.05 * np.arange(-2.0, 202.0)) > 0) + 0.0, np.ones(5) / 5, "valid")[None, :]
    assert residual_lag1(t, sq, w, np.array([0.05]))[0] > 0.5


def test_residual_lag1_white_noise_unbiased_on_short_records():
    """The fit anti-correlates white noise's residuals (about -p / n: -0.25 on 16 lines before
    the correction); relative to that, white noise reads 0 on short records too. (An AR(1) noise
    of lag-1 correlation 0.6 reads only ~0.2 on 16 lines: the fit's trend and sinusoid absorb its
    slow part, so on short records the tempering stays an underestimate.)"""
    rng = np.random.default_rng(5)
    K, n = 3000, 16
    T = np.tile(np.arange(n, dtype=np.float64), (K, 1))
    W = np.ones_like(T)
    nu = np.full(K, 0.06)
    white = rng.normal(size=T.shape)
    assert abs(residual_lag1(T, white, W, nu).mean()) < 0.02
    ar = np.zeros_like(T)
    ar[:, 0] = rng.normal(size=K) / np.sqrt(1 - 0.36)
    for t in range(1, n):
        ar[:, t] = 0.6 * ar[:, t - 1] + rng.normal(size=K)
    assert 0.1 < residual_lag1(T, ar, W, nu).mean() < 0.6


def test_band_loglik_calibrated_on_white_noise():
    """Pure sinusoids in white noise (amplitude / noise 4 per line), two tones 10 % apart, 40 lines
    (1.5 periods): the model is right, so the posterior is calibrated: of the decisions at >= 0.99
    at most ~1 % are wrong, those at 0.9-0.99 are right >= 90 % of the time, and most are decided
    (the tempering does not give up where nothing is correlated)."""
    rng = np.random.default_rng(3)
    n, nus = 40, np.array([0.0375, 0.0375 * 1.1])
    K = 400
    truth = rng.integers(0, 2, K)
    T = np.tile(np.arange(n, dtype=np.float64), (K, 1))
    W = np.ones_like(T)
    Y = 0.5 + 0.4 * np.cos(2 * np.pi * nus[truth][:, None] * T + rng.uniform(0, 2 * np.pi, (K, 1)))
    Y += rng.normal(0, 0.1, Y.shape)
    drift = 0.005
    rss_grid, _, _, _ = ls_spectrum(T, Y, W, hypothesis_grid(nus, drift))
    nu_pk, rss_pk, _, amp, n_rows = peak_frequency(T, Y, W, frequency_grid(0.01, 0.1, n))
    sigma = frequency_sigma(T, W, rss_pk, amp, n_rows)
    ll, llp, s_t = band_loglik(rss_grid, rss_pk, n_rows, residual_lag1(T, Y, W, nu_pk), sigma)
    post = []
    for k in range(K):
        x = (nu_pk[k] / nus - 1) / drift
        lk, _ = track_loglik(ll[k : k + 1], llp[k : k + 1], x[None], (s_t[k] / (nus * drift))[None])
        post.append(np.exp(lk - np.logaddexp.reduce(lk)))
    post = np.array(post)
    best, top = post.argmax(1), post.max(1)
    sure = top >= 0.99
    assert sure.sum() >= 0.5 * K
    assert (best[sure] != truth[sure]).mean() <= 0.01
    mid = (top >= 0.9) & ~sure
    assert mid.sum() >= 20 and (best[mid] == truth[mid]).mean() >= 0.9


def test_track_loglik_common_detune():
    """30 frames of one tone whose oscillator is 2 drifts off: the detune is common to the frames,
    so its prior is paid once (the track fits), and summed frames beat one frame's evidence."""
    D = len(DETUNE)
    F = 30
    curve = -0.5 * ((DETUNE - 2.0) / 0.5) ** 2  # each frame: peak at +2 drifts, width 0.5 drift
    ll = np.zeros((F, 2, D))
    ll[:, 0] = curve
    ll[:, 1] = curve - 3.0  # the other tone fits 3 worse in every frame
    tot, none = track_loglik(ll, np.zeros(F), np.tile([2.0, np.inf], (F, 1)), np.full((F, 2), 0.5))
    assert tot[0] == pytest.approx(-2.0, abs=0.02) and tot[0] > none  # 0.5 * 2^2 once, not 30 times
    assert tot[0] - tot[1] == pytest.approx(3.0 * F, abs=0.05)


def test_edge_sigma_measures_lens_blur():
    """The lens blur measured from the discs' edges along the lines (measure._edge_sigma, which
    sets the rim lines a tone record loses) against the renderer's Gaussian blur: within 15 % on
    linear unclipped discs of 10 and 25 px, within 25 % through a gamma 2.2 curve and 1.5x clipping
    (which read it wide, by 8-21 % at 1 px)."""
    from occjax.decode import frame

    for gamma, bright, tol in ((None, 0.8, 0.15), (2.2, 1.5, 0.25)):
        for blur in (1.0, 2.0, 3.0):
            for r in (10.0, 25.0):
                leds = [Led((200.0, 160.0), r, brightness=bright, freq_hz=2000.0, phase=0.3),
                        Led((520.0, 170.0), r, brightness=bright, freq_hz=3500.0, phase=0.1)]  # fmt: skip
                img = render((400, 800), leds, row_time_s=TR, exposure_s=1e-4, background=0.01, gamma=gamma,
                             jpeg_quality=None if gamma is None else 90, seed=1, blur_sigma=blur)  # fmt: skip
                gray, scale = frame.prepare(img, "rows")
                _, recs, _ = frame.measure_regions_batch(gray, 1 / (2 * 2000.0 * TR), 10, scale)
                got = [x["edge_sigma"] for x in recs]
                assert len(got) == 2 and all(abs(g / blur - 1) < tol for g in got), (gamma, blur, r, got)

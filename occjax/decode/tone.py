"""Tone beacons (``scheme: "tone"``): each LED sends one constant frequency and is identified by it.

A measured frequency ``f`` (relative standard deviation ``s_meas``, from the band fit or the
scatter over a track's frames) of LED i with nominal tone ``F_i`` is modelled in log-frequency:
``ln f ~ N(ln F_i, s^2)``, ``s^2 = s_meas^2 + drift^2`` (transmitter oscillators are off their
nominal by about ``drift``, 1 %). A region fits tone i "within its own uncertainty" when
``|ln(f / F_i)| <= gate * s``; the log-likelihood at the gate is the "unassigned" alternative, so
the frame's joint assignment (:mod:`occjax.decode.assign`) takes a tone only where it explains the
frequency better than a gate-level miss does.

The decoder's tone IDs come from the band profile itself (:func:`band_loglik`,
:func:`track_loglik`), as 2FSOOK symbols do: at each tone's frequency (detuned over the
oscillators' drift) the residual sum of squares of the sinusoid fit, and the log-likelihood
ratio between tones from the RSS difference. A sinusoid fitted to 1-2 periods of a clipped,
blurred square wave leaves a smooth misfit, correlated along the lines, which biases the fitted
frequency by far more than the white-noise sigma (up to 20-35 % on renders of 1.1-1.4 periods):
the log-likelihood is tempered by the residual's integrated correlation time (the misfit counts
as ``n (1 - rho) / (1 + rho)`` independent lines, ``rho`` its lag-1 autocorrelation), so a
record too short to tell two tones apart gives them near-equal likelihoods.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

GATE = 4.0  # |z| beyond which a frequency does not fit a tone (two-sided p = 6e-5)
# detunings at which each tone hypothesis is evaluated, in units of the oscillators' drift (prior
# N(0, 1) in these units); to the gate, so a tone whose oscillator is off by < GATE drifts still fits
DETUNE = np.linspace(-GATE, GATE, 17)
# a record (the lines a region's bands were measured over; of a disc's core, those that measure
# the modulation: without the blurred rim, frame._tone_lines) holding less than one period of the
# map's lowest tone is given no ID: a sinusoid with less than a cycle in view is a smooth shape,
# which the disc's envelope, blur and the fit's trend also make (held-out renders: 3 of 14 IDs
# from such records were wrong at confidence >= 0.99). Such a region still takes part in its
# frame's assignment as the LED it may be, so that its rivals' confidence counts it.
MIN_PERIODS = 1.0
RHO_MAX = 0.98  # (a residual correlated beyond this counts as 1 / 99 of its lines)


@dataclasses.dataclass(frozen=True)
class ToneDecode:
    status: str  # ok | ambiguous | unmatched | insufficient
    led_id: int | None
    confidence: float
    best_id: int | None
    freq_hz: float
    sigma_hz: float
    alternatives: tuple


def tone_loglik(freq_hz, sigma_rel, tones_hz, *, drift: float = 0.01, gate: float = GATE):
    """Log-likelihoods of K measured frequencies under I tones: (ll (K, I), ll_none (K,)).

    freq_hz (K,), sigma_rel (K,) relative measurement standard deviation; tones_hz (I,)."""
    f = np.atleast_1d(np.asarray(freq_hz, np.float64))
    s = np.sqrt(np.atleast_1d(np.asarray(sigma_rel, np.float64)) ** 2 + drift**2)
    F = np.asarray(tones_hz, np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.log(f[:, None] / F[None, :]) / s[:, None]
    norm = -np.log(s * math.sqrt(2 * math.pi))
    ll = np.where(np.isfinite(z), -0.5 * z * z + norm[:, None], -np.inf)
    return ll, -0.5 * gate * gate + norm


def combine_frequencies(freqs_hz, sigmas_hz=None) -> tuple[float, float]:
    """A track's frequency from its frames: (estimate Hz, relative standard deviation).

    Inverse-variance mean of ln f with the per-frame fit sigmas (if given), sigma the larger of
    the formal one and the scatter over frames / sqrt(n) (one frame without a sigma: 1 %)."""
    f = np.asarray(freqs_hz, np.float64)
    ok = np.isfinite(f) & (f > 0)
    f = f[ok]
    if f.size == 0:
        return math.nan, math.nan
    x = np.log(f)
    if sigmas_hz is not None:
        sr = np.asarray(sigmas_hz, np.float64)[ok] / f
        w = np.where(np.isfinite(sr) & (sr > 0), 1.0 / np.maximum(sr, 1e-9) ** 2, 0.0)
    else:
        w = np.zeros_like(x)
    if w.sum() > 0:
        est, formal = float((w * x).sum() / w.sum()), float(1.0 / math.sqrt(w.sum()))
    else:
        est, formal = float(np.median(x)), 0.01
    scatter = float(1.4826 * np.median(np.abs(x - np.median(x))) / math.sqrt(f.size)) if f.size > 1 else 0.0
    return math.exp(est), max(formal, scatter)


def nearest_tone(freq_hz, tones: dict[int, float], tolerance: float = 0.05):
    """Per measurement: ID of the nearest tone within ``tolerance`` (relative), else None. (N,) -> list."""
    ids = np.array(list(tones.keys()))
    fs = np.array(list(tones.values()), np.float64)
    f = np.atleast_1d(np.asarray(freq_hz, np.float64))
    rel = np.abs(f[:, None] / fs[None, :] - 1.0)
    j = np.argmin(rel, axis=1)
    ok = rel[np.arange(len(f)), j] <= tolerance
    return [int(ids[jj]) if o else None for jj, o in zip(j, ok, strict=True)]


def tone_track(
    freqs_hz,
    tones: dict[int, float],
    *,
    sigmas_hz=None,
    drift: float = 0.01,
    gate: float = GATE,
    min_confidence: float = 0.99,
    min_frames: int = 1,
    tolerance: float | None = None,
) -> ToneDecode:
    """ID of a track on its own (no other region of its frames considered) from its per-frame
    frequency measurements (Hz) in the log-frequency model. ``tolerance`` (relative), if given,
    also caps the gate."""
    f = np.asarray(freqs_hz, np.float64)
    f = f[np.isfinite(f)]
    ids = list(tones.keys())
    if f.size < min_frames or f.size == 0:
        return decision(None, None, ids)
    est, s_rel = combine_frequencies(freqs_hz, sigmas_hz)
    fs = np.array(list(tones.values()), np.float64)
    ll, ll_none = tone_loglik([est], [s_rel], fs, drift=drift, gate=gate)
    ll = ll[0]
    if tolerance is not None:
        ll = np.where(np.abs(est / fs - 1) <= tolerance, ll, np.where(ll > ll_none[0], ll_none[0], ll))
    return decision(ll, float(ll_none[0]), ids, min_confidence=min_confidence, freq_hz=est, sigma_hz=s_rel * est)


def decision(ll, ll_none, ids, *, min_confidence: float = 0.99, freq_hz=math.nan, sigma_hz=math.nan) -> ToneDecode:
    """A region's or track's tone ID from its log-likelihood per ID ``ll`` (I,) and of "none"
    (``ll_none``): the best ID if it beats "none" and its posterior among the IDs reaches
    ``min_confidence`` (``ok``), else ``unmatched`` / ``ambiguous``; ``ll`` None: ``insufficient``."""
    if ll is None or len(ll) == 0:
        return ToneDecode("insufficient", None, 0.0, None, float(freq_hz), float(sigma_hz), ())
    ll = np.asarray(ll, np.float64)
    ids = np.asarray(ids)
    post = np.exp(ll - np.logaddexp.reduce(ll))
    order = np.argsort(-ll, kind="stable")
    b = int(order[0])
    alts = tuple((int(ids[k]), float(ll[k] - ll[b])) for k in order[:4])
    best = int(ids[b])
    if not ll[b] > ll_none:
        return ToneDecode("unmatched", None, float(post[b]), best, float(freq_hz), float(sigma_hz), alts)
    if post[b] < min_confidence:
        return ToneDecode("ambiguous", None, float(post[b]), best, float(freq_hz), float(sigma_hz), alts)
    return ToneDecode("ok", best, float(post[b]), best, float(freq_hz), float(sigma_hz), alts)


def hypothesis_grid(nus, drift: float) -> np.ndarray:
    """Frequencies (cycles/line) at which the tone hypotheses ``nus`` (I,) are evaluated, tone-major:
    (I * len(DETUNE),), each tone times ``1 + drift * DETUNE``."""
    return (np.asarray(nus, np.float64)[:, None] * (1.0 + drift * DETUNE)[None, :]).ravel()


def band_loglik(rss_grid, rss_peak, n_rows, rho, sigma_peak):
    """Tempered log-likelihoods of K band profiles under I tone hypotheses (module docstring).

    rss_grid (K, I * len(DETUNE)): RSS of the sinusoid fit at :func:`hypothesis_grid`; rss_peak (K,):
    at the band peak; n_rows (K,) lines; rho (K,) lag-1 autocorrelation of the fit's residual;
    sigma_peak (K,) the peak frequency's white-noise Cramer-Rao sigma (cycles/line).
    With ``s^2 = RSS_min / (n - 5)`` (the best fit's residual variance, misfit included) and
    ``tau = (1 + rho) / (1 - rho)``: ``ll = -(RSS - RSS_min) / (2 s^2 tau)``.
    Returns ll (K, I, len(DETUNE)) (no drift prior yet), ll_peak (K,) the same at the peak, and
    the peak's tempered sigma ``sqrt(tau) sigma_peak`` (K,), the width of ll about the peak."""
    K = len(rss_peak)
    R = np.asarray(rss_grid, np.float64).reshape(K, -1, len(DETUNE))
    rss_peak = np.asarray(rss_peak, np.float64)
    ref = np.minimum(rss_peak, R.min(axis=(1, 2), initial=np.inf))
    s2 = np.maximum(ref / np.maximum(np.asarray(n_rows, np.float64) - 5, 1), 1e-300)
    r = np.clip(np.asarray(rho, np.float64), 0.0, RHO_MAX)
    tau = (1 + r) / (1 - r)
    w = 1.0 / (2 * s2 * tau)
    return -(R - ref[:, None, None]) * w[:, None, None], -(rss_peak - ref) * w, np.sqrt(tau) * sigma_peak


def track_loglik(ll_grid, ll_peak, peak_detune, peak_sigma, *, max_detune: float | None = None, gate: float = GATE):
    """A track's log-likelihood per tone from its F frames' :func:`band_loglik`: (ll (I,), ll_none).

    ll_grid (F, I, D), ll_peak (F,); peak_detune, peak_sigma (F, I): each frame's band peak, its
    detune from each tone and its tempered sigma (units of drift). A frame's log-likelihood at a
    detune is the larger of the grid's (interpolated) and the quadratic about its peak
    (``ll_peak - ((x - x_peak) / sigma)^2 / 2``; exact near the peak, where the grid is coarse for
    long records). The oscillator's detune is common to the frames: their log-likelihoods are
    summed at each detune (the grid, every frame's peak and the frames' combined peak), the N(0, 1)
    drift prior is added once and the best detune kept. "None of the tones" is every frame at its
    own peak, less the gate (as the log-frequency model's ``z = gate``). max_detune (units of
    drift) narrows the range (a relative tolerance)."""
    ll_grid = np.asarray(ll_grid, np.float64)
    F, n_tones, D = ll_grid.shape
    ll_peak = np.asarray(ll_peak, np.float64)
    xp = np.asarray(peak_detune, np.float64).reshape(F, n_tones)
    sp = np.maximum(np.asarray(peak_sigma, np.float64).reshape(F, n_tones), 1e-12)
    lim = DETUNE[-1] if max_detune is None else min(DETUNE[-1], max_detune)
    near = np.abs(xp) <= DETUNE[-1] + 4 * sp  # (frames whose peak is out of range add no candidate)
    prec = np.where(near, 1.0 / sp**2, 0.0)
    combined = (prec * np.where(near, xp, 0.0)).sum(axis=0) / (prec.sum(axis=0) + 1.0)  # (I,) prior N(0, 1)
    x = np.concatenate([np.broadcast_to(DETUNE, (n_tones, D)), np.where(near, xp, 0.0).T, combined[:, None]], axis=1)
    ok = np.abs(x) <= lim + 1e-12
    step = DETUNE[1] - DETUNE[0]
    pos = (np.clip(x, DETUNE[0], DETUNE[-1]) - DETUNE[0]) / step
    j = np.minimum(pos.astype(np.int64), D - 2)
    frac = pos - j
    i = np.arange(n_tones)[:, None]
    val = (1 - frac) * ll_grid[:, i, j] + frac * ll_grid[:, i, j + 1]  # (F, I, M) interpolated
    quad = ll_peak[:, None, None] - 0.5 * ((x[None] - xp[:, :, None]) / sp[:, :, None]) ** 2
    val = np.maximum(val, np.where(near[:, :, None], quad, -np.inf))
    tot = np.where(ok, val.sum(axis=0) - 0.5 * x * x, -np.inf)
    return tot.max(axis=1), float(ll_peak.sum()) - 0.5 * gate * gate

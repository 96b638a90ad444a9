"""Tone beacons (``scheme: "tone"``): each LED sends one constant frequency and is identified by it.

A measured frequency ``f`` (relative standard deviation ``s_meas``, from the band fit or the
scatter over a track's frames) of LED i with nominal tone ``F_i`` is modelled in log-frequency:
``ln f ~ N(ln F_i, s^2)``, ``s^2 = s_meas^2 + drift^2`` (transmitter oscillators are off their
nominal by about ``drift``, 1 %). A region fits tone i "within its own uncertainty" when
``|ln(f / F_i)| <= gate * s``; the log-likelihood at the gate is the "unassigned" alternative, so
the frame's joint assignment (:mod:`occjax.decode.assign`) takes a tone only where it explains the
frequency better than a gate-level miss does.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

GATE = 4.0  # |z| beyond which a frequency does not fit a tone (two-sided p = 6e-5)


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
    frequency measurements (Hz). ``tolerance`` (relative), if given, also caps the gate."""
    f = np.asarray(freqs_hz, np.float64)
    f = f[np.isfinite(f)]
    if f.size < min_frames or f.size == 0:
        return ToneDecode("insufficient", None, 0.0, None, float("nan"), float("nan"), ())
    est, s_rel = combine_frequencies(freqs_hz, sigmas_hz)
    ids = np.array(list(tones.keys()))
    fs = np.array(list(tones.values()), np.float64)
    ll, ll_none = tone_loglik([est], [s_rel], fs, drift=drift, gate=gate)
    ll, ll_none = ll[0], float(ll_none[0])
    post = np.exp(ll - np.logaddexp.reduce(ll))
    order = np.argsort(-ll)
    b = int(order[0])
    alts = tuple((int(ids[k]), float(ll[k] - ll[b])) for k in order[:4])
    fits = ll[b] > ll_none and (tolerance is None or abs(est / fs[b] - 1) <= tolerance)
    if not fits:
        return ToneDecode("unmatched", None, float(post[b]), int(ids[b]), est, s_rel * est, alts)
    if post[b] < min_confidence:
        return ToneDecode("ambiguous", None, float(post[b]), int(ids[b]), est, s_rel * est, alts)
    return ToneDecode("ok", int(ids[b]), float(post[b]), int(ids[b]), est, s_rel * est, alts)

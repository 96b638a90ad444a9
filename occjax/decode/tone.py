"""Tone beacons (``scheme: "tone"``): each LED sends one constant frequency and is identified by it.

Transmitter oscillators drift (about 2 %), so a measured frequency is matched to the nearest
nominal tone within ``tolerance`` (relative), and a track's ID posterior treats each nominal tone as
a Gaussian in frequency with sigma ``sqrt(sigma_meas^2 + (drift * f)^2)``. ``confidence`` is the
posterior of the best tone; a track whose frequency is outside every tolerance band is
``unmatched``, one whose best posterior is below ``min_confidence`` is ``ambiguous``.
"""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass(frozen=True)
class ToneDecode:
    status: str  # ok | ambiguous | unmatched | insufficient
    led_id: int | None
    confidence: float
    best_id: int | None
    freq_hz: float
    sigma_hz: float
    alternatives: tuple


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
    tolerance: float = 0.05,
    drift: float = 0.01,
    min_confidence: float = 0.99,
    min_frames: int = 1,
) -> ToneDecode:
    """ID of a track from its per-frame frequency measurements (Hz)."""
    f = np.asarray(freqs_hz, np.float64)
    f = f[np.isfinite(f)]
    if f.size < min_frames or f.size == 0:
        return ToneDecode("insufficient", None, 0.0, None, float("nan"), float("nan"), ())
    est = float(np.median(f))
    sig_meas = float(1.4826 * np.median(np.abs(f - est)) / np.sqrt(f.size)) if f.size > 1 else 0.01 * est
    ids = np.array(list(tones.keys()))
    fs = np.array(list(tones.values()), np.float64)
    sig = np.sqrt(sig_meas**2 + (drift * fs) ** 2)
    ll = -0.5 * ((est - fs) / sig) ** 2 - np.log(sig)
    post = np.exp(ll - np.logaddexp.reduce(ll))
    order = np.argsort(-post)
    b = int(order[0])
    alts = tuple((int(ids[k]), float(post[k])) for k in order[:3])
    if abs(est / fs[b] - 1) > tolerance:
        return ToneDecode("unmatched", None, float(post[b]), int(ids[b]), est, sig_meas, alts)
    if post[b] < min_confidence:
        return ToneDecode("ambiguous", None, float(post[b]), int(ids[b]), est, sig_meas, alts)
    return ToneDecode("ok", int(ids[b]), float(post[b]), int(ids[b]), est, sig_meas, alts)

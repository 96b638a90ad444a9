"""Read-out (row) time from a capture of an LED of known frequency.

Phones rarely publish the rolling-shutter line time and it changes with resolution and frame rate.
An LED blinking at a known ``f`` draws bands of spatial frequency ``nu = f * row_time`` cycles per
line, so ``row_time = nu / f``: each region's ``nu`` is measured with the least-squares band
spectrum (no row time needed), searched over ``[f t_min, min(0.5, f t_max)]``. The per-region
sigma is the Cramer-Rao bound of a sinusoid's frequency, ``var(omega) = 12 s^2 / (A^2 N (N^2 - 1))``
(``s`` the residual noise per line, ``A`` the band amplitude, ``N`` lines); across regions and frames
the estimates are combined by inverse variance, and the sigma reported is the larger of the
combined bound and the scatter-based standard error (model errors are not in the bound).
Aliasing: if ``f`` exceeds ``1 / (2 row_time)`` the bands alias and cannot be measured; the search
stops at 0.5 cycle/line and a peak right at that limit is flagged.
"""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np

from . import frequency
from .frame import measure_regions
from .regions import prepare


@dataclasses.dataclass(frozen=True)
class RowTimeEstimate:
    row_time_s: float
    sigma_s: float
    n_regions: int
    per_region: list  # [{frame, nu, sigma_nu, row_time_s, depth}]


def _regions_nu(gray, scale, freq_hz, t_min, t_max, min_led_px):
    dark = min(1.0 / (2 * freq_hz * t_min), gray.shape[0] / 8)
    items, recs, _ = measure_regions(gray, dark, min_led_px, scale)
    if not items:
        return []
    T, Y, W = frequency.pad_batch(items)
    grid = frequency.frequency_grid(freq_hz * t_min, min(0.5, freq_hz * t_max), T.shape[1], oversample=2.0)
    nu, rss, rss0, amp, n = frequency.peak_frequency(T, Y, W, grid, refine_passes=2)
    out = []
    for k in range(len(recs)):
        N = float(n[k])
        wmean = float(W[k][W[k] > 0].mean())
        s2 = rss[k] / max(N - 4, 1) / wmean  # per-line noise variance
        var_w = 12 * s2 / (max(amp[k], 1e-12) ** 2 * N * (N * N - 1))
        fstat = ((rss0[k] - rss[k]) / 2) / max(rss[k] / max(N - 4, 1), 1e-15)
        if amp[k] < 0.05 or fstat < 25:
            continue
        out.append({"nu": float(nu[k]), "sigma_nu": math.sqrt(var_w) / (2 * math.pi), "depth": float(amp[k])})
    return out


def estimate_row_time(
    images,
    freq_hz: float,
    *,
    readout_axis: str = "rows",
    row_time_range_s=(2e-6, 2e-4),
    min_led_px: float = 20.0,
) -> RowTimeEstimate:
    """Estimate ``row_time_s`` from images (iterable of arrays) of an LED blinking at ``freq_hz``."""
    if not freq_hz > 0:
        raise ValueError(f"freq_hz must be positive, got {freq_hz!r}")
    t_min, t_max = row_time_range_s
    per = []
    for i, img in enumerate(images):
        gray, scale = prepare(img, readout_axis)
        for r in _regions_nu(gray, scale, freq_hz, t_min, t_max, min_led_px):
            per.append({"frame": i, **r, "row_time_s": r["nu"] / freq_hz})
    if not per:
        raise ValueError(
            f"no banded LED found: is an LED blinking at {freq_hz} Hz in view, and row_time_s in {row_time_range_s}?"
        )
    nu = np.array([p["nu"] for p in per])
    sg = np.maximum(np.array([p["sigma_nu"] for p in per]), 1e-12)
    if np.any(nu > 0.49):
        warnings.warn(
            f"band frequency at the line Nyquist limit: {freq_hz} Hz may alias (row time > {0.5 / freq_hz:.3g} s)",
            stacklevel=2,
        )
    w = 1 / sg**2
    mean = float((w * nu).sum() / w.sum())
    sig = float(math.sqrt(1 / w.sum()))
    if len(nu) > 1:
        sig = max(sig, float(nu.std(ddof=1) / math.sqrt(len(nu))))
    return RowTimeEstimate(mean / freq_hz, sig / freq_hz, len(per), per)


def row_time_from_lines(nus, freqs_hz, row_time_range_s=(2e-6, 2e-4)):
    """Row time that best maps measured band frequencies (cycles/line) onto a known frequency set.

    Robust score: sum over regions of min_f |log(nu / (f t))| clipped at 0.1. Returns (t, fraction
    of regions explained within 10 %). A single-frequency scene (all f0) is ambiguous by the ratios
    of the set; the shortest such t wins only on ties.
    """
    nus = np.asarray(nus, np.float64)
    fs = np.asarray(freqs_hz, np.float64)
    t = np.geomspace(row_time_range_s[0], row_time_range_s[1], 4000)
    d = np.abs(np.log(nus[None, :, None] / (fs[None, None, :] * t[:, None, None]))).min(axis=2)
    score = np.minimum(d, 0.1).sum(axis=1)
    b = int(np.argmin(score))
    # refine: median of the implied row times of the explained regions
    f_assigned = fs[np.argmin(np.abs(np.log(nus[:, None] / (fs[None, :] * t[b]))), axis=1)]
    implied = nus / f_assigned
    good = np.abs(np.log(implied / t[b])) < 0.1
    tb = float(np.median(implied[good])) if good.any() else float(t[b])
    return tb, float(good.mean())

"""Read-out (row) time as a calibration result: per-frame estimates combined with uncertainty.

Per frame, :func:`occjax.decode.rowtime.estimate_row_time` measures the band frequency ``nu``
(cycles per line) of an LED blinking at the known ``f`` and returns ``row_time = nu / f`` with its
sigma (sinusoid-frequency CRLB, floored by the scatter of the frame's regions). Frames are
independent captures, so :func:`combine_row_times` takes their inverse-variance weighted mean
after rejecting gross outliers (more than ``reject_sigma`` robust standard deviations from the
median: a frame where the LED was partly occluded or the band fit locked on a harmonic), and
reports ``sigma = sigma_bound * max(1, sqrt(chi2 / dof))`` (Birge ratio: if the frames scatter
more than their own sigmas say, the combined sigma grows accordingly).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np

from occjax.calibrate.errors import CalibrationError


@dataclass
class RowTimeResult:
    row_time_s: float
    sigma_row_time_s: float
    frames_used: int
    rejected_frames: list[int]
    skipped_frames: list[int]  # no banded LED found
    chi2_per_dof: float
    birge_ratio: float
    per_frame: list[dict] = field(default_factory=list)  # {frame, row_time_s, sigma_s}

    def summary(self) -> dict:
        return dict(
            row_time_s=self.row_time_s,
            sigma_row_time_s=self.sigma_row_time_s,
            frames_used=self.frames_used,
            rejected_frames=self.rejected_frames,
            skipped_frames=self.skipped_frames,
            chi2_per_dof=self.chi2_per_dof,
            birge_ratio=self.birge_ratio,
        )


def combine_row_times(values, sigmas, frames=None, reject_sigma: float = 5.0) -> RowTimeResult:
    """Combine per-frame row times (s) and their 1-sigma (s); see the module docstring."""
    v = np.asarray(values, np.float64).ravel()
    s = np.asarray(sigmas, np.float64).ravel()
    frames = list(range(len(v))) if frames is None else [int(f) for f in frames]
    if v.shape != s.shape or len(frames) != len(v):
        raise ValueError(f"values, sigmas and frames must have the same length ({v.size}, {s.size}, {len(frames)})")
    ok = np.isfinite(v) & np.isfinite(s) & (s > 0) & (v > 0)
    if not ok.any():
        raise CalibrationError("no frame gave a row-time estimate (is the LED of known frequency in view?)")
    med = np.median(v[ok])
    mad = 1.4826 * np.median(np.abs(v[ok] - med))
    spread = np.maximum(np.maximum(mad, s), 1e-6 * med)
    good = ok & (np.abs(v - med) <= reject_sigma * spread)
    w = 1.0 / s[good] ** 2
    mean = float(np.sum(w * v[good]) / np.sum(w))
    bound = float(math.sqrt(1.0 / np.sum(w)))
    n = int(good.sum())
    chi2 = float(np.sum(w * (v[good] - mean) ** 2))
    chi2_dof = chi2 / (n - 1) if n > 1 else math.nan
    birge = max(1.0, math.sqrt(chi2_dof)) if n > 1 else 1.0
    per = [
        dict(frame=f, row_time_s=float(a), sigma_s=float(b), used=bool(g))
        for f, a, b, g in zip(frames, v, s, good, strict=True)
    ]
    return RowTimeResult(
        row_time_s=mean,
        sigma_row_time_s=bound * birge,
        frames_used=n,
        rejected_frames=[f for f, o, g in zip(frames, ok, good, strict=True) if o and not g],
        skipped_frames=[f for f, o in zip(frames, ok, strict=True) if not o],
        chi2_per_dof=chi2_dof,
        birge_ratio=birge,
        per_frame=per,
    )


def _decoder_estimator(readout_axis: str, **kw) -> Callable:
    from occjax.decode.rowtime import estimate_row_time

    def est(img, known_hz):
        e = estimate_row_time([img], known_hz, readout_axis=readout_axis, **kw)
        return e.row_time_s, e.sigma_s

    return est


def calibrate_row_time(
    images: Iterable,
    known_hz: float,
    *,
    readout_axis: str = "rows",
    estimator: Callable | None = None,
    reject_sigma: float = 5.0,
    known_hz_rel_sigma: float = 0.0,
    **estimator_kw,
) -> RowTimeResult:
    """Row time from frames of an LED blinking at ``known_hz``.

    images: iterable of arrays, or of ``(index, array)`` pairs (as ``Recording.iter_frames()``
    yields; an Exception in place of an array counts as a skipped frame). ``estimator(img, hz)
    -> (row_time_s, sigma_s)`` defaults to :func:`occjax.decode.rowtime.estimate_row_time` per
    frame; a frame where it raises ValueError (no banded LED) is skipped and reported.
    ``known_hz_rel_sigma``: relative 1-sigma of the LED's frequency (its clock), added in
    quadrature (row_time = nu / f, so a 0.1 % frequency error is a 0.1 % row-time error that no
    number of frames averages away).
    """
    if not (known_hz > 0 and math.isfinite(known_hz)):
        raise ValueError(f"known_hz must be a positive frequency, got {known_hz!r}")
    est = estimator or _decoder_estimator(readout_axis, **estimator_kw)
    vals, sigs, idx, skipped = [], [], [], []
    import warnings

    for k, item in enumerate(images):
        i, img = item if isinstance(item, tuple) else (k, item)
        if isinstance(img, Exception):
            skipped.append(int(i))
            continue
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                t, s = est(img, known_hz)
        except ValueError:
            skipped.append(int(i))
            continue
        vals.append(t)
        sigs.append(s)
        idx.append(int(i))
    if not vals:
        raise CalibrationError(
            f"no frame shows a banded LED at {known_hz} Hz ({len(skipped)} frames tried): point the camera at "
            "the LED, use a short exposure, and check --known-hz"
        )
    res = combine_row_times(vals, sigs, idx, reject_sigma)
    res.skipped_frames = sorted(res.skipped_frames + skipped)
    if known_hz_rel_sigma:
        res.sigma_row_time_s = math.hypot(res.sigma_row_time_s, known_hz_rel_sigma * res.row_time_s)
    return res

"""Band frequency of every banded capture in a frame (cycles per read-out line), and the row time.

An LED blinking at ``f`` draws bands of ``nu = f * row_time`` cycles per line. Everything the
camera does to the light at a pixel (vignetting, diffuser, lens glare, tone curve, black level,
the exposure window's blur of the square wave, JPEG's smooth-block coding) is a pointwise, slowly
varying transform of the LED's phase at that pixel's line, and the phase is exactly linear in
the line index (constant ``f``, constant line time). So a line profile is, to first order, a
smooth envelope times a periodic function of ``nu y``: the envelope only modulates the amplitude,
which leaves an estimate of ``nu`` unbiased, and the periodic function is a harmonic series
(a square wave's odd harmonics, all harmonics at duty != 1/2 or through a tone curve).

Two kinds of banded capture are measured (:func:`measure_bands`):

- **led**: bright regions of the decoder (:func:`occjax.decode.frame.measure_regions`: the disc's
  line means, background-subtracted and divided by the disc level), tried first;
- **flicker**, when there are none (the standard read-out-time frame: the whole sensor lit
  through a diffuser, as gyroflow's ``rollingshutter`` and OpenDroneMap's guides do it, is one
  region cut by every border): the lit columns (their mean over all lines is at least a quarter
  of the brightest column's) are averaged per line in strips across the frame, each strip's
  profile ``E (1 + m)`` (smooth envelope E, periodic band modulation m) is fitted by alternating
  least squares (:func:`smooth_fit` for E, :func:`band_fit` for m). Adjacent strips whose
  frequencies agree form a zone (two LEDs lighting two halves of the diffuser give two zones);
  each zone's columns are averaged and fitted again.

Fit (:func:`band_fit`, batched over profiles): weighted least squares of
``sum_j c_j cos(pi j (y - y_0 + 1/2) / L) + sum_k (a_k cos 2 pi k nu (y - y_c) + b_k sin ...)``,
a cosine trend too slow to follow the bands (what the envelope left) and harmonics up to 0.45
cycle/line, Gauss-Newton in ``nu`` with the linear terms projected out (variable projection: the
step is ``d_perp . r / |d_perp|^2``, ``d`` the model's derivative in ``nu``, ``d_perp`` its part
orthogonal to the linear basis). Start: the periodogram peak, refined with one harmonic, then
with all. A square wave's fundamental dominates its harmonics whatever the duty and exposure,
so the spectral peak is the fundamental. Its 1-sigma is the sandwich (Huber-White) form
``sqrt(var(sum g_y)) / |d_perp|^2`` with ``g_y = w_y d_perp,y r_y`` and ``var`` a
Bartlett-weighted autocovariance over ``HAC_LAGS`` lines (JPEG codes 8-16-line blocks; sensor
row noise is correlated); for white noise it is the Cramer-Rao form ``sigma^2 / |d_perp|^2``,
and it is never taken below it. Measured accuracy and limits: docs/calibration.md.

:func:`estimate_row_time` turns the bands of a set of images into ``row_time = nu / f`` for one
known ``f``; :mod:`occjax.calibrate.rowtime` handles several tones, consistency and warnings.
"""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np

from . import frequency
from .frame import measure_regions
from .regions import prepare

HAC_LAGS = 16  # lines of residual autocorrelation taken into the sigma (a JPEG 4:2:0 MCU is 16 lines)
MAX_HARMONICS = 32
HARMONIC_LIMIT = 0.45  # harmonics are fitted up to this many cycles per line (line Nyquist limit: 0.5)
LIT_FRACTION = 0.25  # a column / line is lit when its level is >= this fraction of the brightest one
WHOLE_SENSOR = 0.5  # flicker frame: lit columns, lit lines and banded strips each cover >= this fraction
MIN_PERIODS = 3.0  # a flicker frame's record holds at least this many band periods
MIN_PERIODS_LED = 1.5  # an LED region's lines hold at least this many band periods


@dataclasses.dataclass(frozen=True)
class Band:
    """One banded region of one frame. Lines/columns are in the oriented frame (lines = read-out)."""

    kind: str  # "flicker" (whole-sensor or a zone of it) or "led"
    nu: float  # band frequency, cycles per line
    sigma_nu: float  # 1-sigma (sandwich, >= Cramer-Rao bound)
    amplitude: float  # fundamental's amplitude relative to the mean level
    n_lines: int
    n_harmonics: int
    lines: tuple[int, int]  # first and last line used
    across: tuple[int, int]  # first and last column used (flicker), or the region's box columns (led)
    hac_ratio: float  # sandwich sigma / white-noise sigma (>> 1: correlated residual or misfit)
    frame: int = 0

    @property
    def periods(self) -> float:
        return self.nu * self.n_lines

    def to_dict(self) -> dict:
        return {**dataclasses.asdict(self), "periods": self.periods}


# ------------------------------------------------------------------------------------------ fit


def cosine_basis(t, length, n_terms):
    """Smooth trend basis ``cos(pi j (t + 1/2) / length)``, j < n_terms: t (..., L) lines from the
    record's first line -> (..., L, n_terms). Its highest frequency, ``(n_terms - 1) / (2 length)``
    cycles/line, is the same everywhere in the record (a polynomial's zeros crowd at the ends)."""
    j = np.arange(n_terms)
    return np.cos(np.pi * j * (np.asarray(t)[..., None] + 0.5) / np.asarray(length)[..., None, None])


def trend_terms(periods):
    """Trend terms for a record holding ``periods`` band periods: the trend's highest frequency
    stays <= 1/8 of the band frequency (terms - 1 = periods / 4), 3..17 terms."""
    return np.clip(np.floor(np.asarray(periods, np.float64) / 4) + 1, 3, 17).astype(int)


def _basis(T, W, nu, n_harm, n_trend, H, J):
    """Design matrix (K, L, J + 2H), its column mask (K, J + 2H) and pieces: a cosine trend
    (``n_trend`` (K,) of J terms) and harmonic pairs k <= n_harm (K,) of H at nu; masked
    columns are zero (held at 0 by a ridge in :func:`_solve`)."""
    used = W > 0
    first = np.where(used, T, np.inf).min(axis=1, keepdims=True)
    last = np.where(used, T, -np.inf).max(axis=1, keepdims=True)
    dt = np.where(used, T - 0.5 * (first + last), 0.0)  # phase origin at the record's centre
    on_t = (np.arange(J)[None, :] < n_trend[:, None]).astype(np.float64)  # (K, J)
    trend = cosine_basis(np.where(used, T - first, 0.0), (last - first + 1)[:, 0], J) * on_t[:, None, :]
    k = np.arange(1, H + 1)
    ph = 2 * np.pi * nu[:, None, None] * k[None, None, :] * dt[:, :, None]  # (K, L, H)
    on_h = (k[None, :] <= n_harm[:, None]).astype(np.float64)  # (K, H)
    c, s = np.cos(ph) * on_h[:, None, :], np.sin(ph) * on_h[:, None, :]
    B = np.concatenate([trend, c, s], axis=-1) * used[..., None]
    return B, np.concatenate([on_t, on_h, on_h], axis=1), dt, c, s


def _solve(B, W, y, on):
    """Weighted LS coefficients (K, P), with masked columns pinned to 0. Returns coef, N, (BW)^T."""
    BWt = np.swapaxes(B * W[..., None], 1, 2)
    N = BWt @ B
    P = B.shape[-1]
    scale = np.maximum(np.trace(N, axis1=1, axis2=2)[:, None] / P, 1e-300)
    N = N + np.eye(P)[None] * (scale * (1e-12 + (1.0 - on)))[:, :, None]
    return np.linalg.solve(N, (BWt @ y[..., None]))[..., 0], N, BWt


def _gauss_newton_pieces(T, Y, W, nu, n_h, n_trend, H, J, parts=False):
    """Residual r, the nu-derivative's part orthogonal to the linear basis d_perp, its weighted
    norm^2, and the fundamental's (cos, sin) coefficients, at nu [, the fitted trend and periodic
    parts (K, L) with ``parts``]."""
    B, on, dt, c, s = _basis(T, W, nu, n_h, n_trend, H, J)
    coef, N, BWt = _solve(B, W, Y, on)
    r = Y - (B @ coef[..., None])[..., 0]
    a, b = coef[:, J : J + H], coef[:, J + H :]
    k = np.arange(1, H + 1)[None, None, :]
    d = (2 * np.pi * k * dt[:, :, None] * (-a[:, None, :] * s + b[:, None, :] * c)).sum(-1)  # (K, L)
    dp = d - (B @ np.linalg.solve(N, BWt @ d[..., None]))[..., 0]
    den = np.maximum((W * dp * dp).sum(1), 1e-300)
    if not parts:
        return r, dp, den, a[:, 0], b[:, 0]
    trend = (B[..., :J] @ coef[:, :J, None])[..., 0]
    return r, dp, den, a[:, 0], b[:, 0], trend, Y - r - trend


def band_fit(T, Y, W, nu0, *, n_trend=None, max_harmonics: int = MAX_HARMONICS, iterations=(3, 4)):
    """Refine band frequencies of K profiles. T, Y, W: (K, L) line index, profile, weight (0 = unused);
    nu0: (K,) start (cycles/line, within ~1/(4 n_lines) of the peak); n_trend: (K,) cosine trend
    terms (default :func:`trend_terms` of the start's periods). ``iterations``: Gauss-Newton steps
    with the fundamental only, then with all harmonics. Returns a dict of (K,) arrays: nu,
    sigma_nu (sandwich), sigma_nu_white (Cramer-Rao form), amplitude (fundamental, profile
    units), harmonics (how many fitted), rss, dof, n_lines; and (K, L) the fitted trend and
    periodic parts of the profile."""
    T, Y, W = (np.asarray(a, np.float64) for a in (T, Y, W))
    nu = np.asarray(nu0, np.float64).copy()
    n_lines = (W > 0).sum(axis=1)
    span = np.maximum(np.where(W > 0, T, -np.inf).max(1) - np.where(W > 0, T, np.inf).min(1), 1.0)
    if n_trend is None:
        n_trend = trend_terms(nu * (span + 1))
    n_trend = np.minimum(np.asarray(n_trend, int), np.maximum(n_lines // 8, 1))
    J = int(n_trend.max())
    # harmonics up to HARMONIC_LIMIT cycles/line, keeping >= 4 lines per parameter. (Harmonics
    # above the Nyquist limit fold onto the record; fitting them too, with or without a 1/k prior,
    # measured no better: near a ratio of small integers they are collinear with lower ones.)
    h_dof = ((n_lines / 4 - n_trend) // 2).astype(int)
    n_h = np.clip(np.minimum(np.floor(HARMONIC_LIMIT / np.maximum(nu, 1e-9)).astype(int), h_dof), 1, max_harmonics)
    H = int(n_h.max())
    for stage_h, n_it in zip((np.ones_like(n_h), n_h), iterations, strict=True):
        for _ in range(n_it):
            r, dp, den, _, _ = _gauss_newton_pieces(T, Y, W, nu, stage_h, n_trend, H, J)
            step = (W * dp * r).sum(1) / den
            lim = 0.25 / (stage_h * span)
            nu = nu + np.clip(step, -lim, lim)
    r, dp, den, a1, b1, trend, periodic = _gauss_newton_pieces(T, Y, W, nu, n_h, n_trend, H, J, parts=True)
    n_par = n_trend + 2 * n_h + 1
    dof = np.maximum(n_lines - n_par, 1)
    rss = (W * r * r).sum(1)
    # white (Cramer-Rao form): var(nu) = sigma^2 / |d_perp|_W^2 with sigma^2 = rss / dof (weights = 1 / var)
    var_white = rss / dof / den
    # sandwich with Bartlett-weighted autocovariances of the score (lags along the profile index)
    g = W * dp * r * np.sqrt(n_lines / dof)[:, None]
    L = g.shape[1]
    nfft = 1 << int(math.ceil(math.log2(2 * L)))
    G = np.fft.rfft(g, nfft, axis=1)
    acf = np.fft.irfft(G * np.conj(G), nfft, axis=1)[:, : HAC_LAGS + 1]
    lag_w = 1.0 - np.arange(HAC_LAGS + 1) / (HAC_LAGS + 1)
    lag_w[1:] *= 2
    var_hac = np.maximum((acf * lag_w[None]).sum(1), 0.0) / den**2
    return dict(
        nu=nu,
        sigma_nu=np.sqrt(np.maximum(var_hac, var_white)),
        sigma_nu_white=np.sqrt(var_white),
        amplitude=np.hypot(a1, b1),
        harmonics=n_h,
        rss=rss,
        dof=dof,
        n_lines=n_lines,
        trend=trend,
        periodic=periodic,
    )


def _fft_start(Y, nu_lo, nu_hi, pad: int = 8):
    """Start frequency of evenly sampled profiles Y (K, L): peak of the Hann-windowed periodogram
    (zero-padded ``pad`` x) in [nu_lo, nu_hi], parabolic interpolation in log power. Returns nu (K,)."""
    K, L = Y.shape
    nfft = 1 << int(math.ceil(math.log2(pad * L)))
    win = np.hanning(L)
    y = (Y - Y.mean(axis=1, keepdims=True)) * win
    P = np.abs(np.fft.rfft(y, nfft, axis=1)) ** 2
    f = np.arange(P.shape[1]) / nfft
    inb = (f >= nu_lo) & (f <= nu_hi)
    P = np.where(inb[None], P, 0.0)
    i = np.clip(P.argmax(axis=1), 1, P.shape[1] - 2)
    k = np.arange(K)
    l0, l1, l2 = (np.log(np.maximum(P[k, j], 1e-300)) for j in (i - 1, i, i + 1))
    den = l0 - 2 * l1 + l2
    off = np.where(den < 0, 0.5 * (l0 - l2) / np.where(den < 0, den, -1.0), 0.0)
    return (i + np.clip(off, -0.5, 0.5)) / nfft


def _start_nu(T, Y, W, nu_lo, nu_hi):
    """Peak of the least-squares sinusoid spectrum over [nu_lo, nu_hi]: nu (K,), amplitude, F statistic."""
    grid = frequency.frequency_grid(nu_lo, nu_hi, T.shape[1], oversample=2.0)
    nu, rss, rss0, amp, n = frequency.peak_frequency(T, Y, W, grid, refine_passes=2)
    fstat = ((rss0 - rss) / 2) / np.maximum(rss / np.maximum(n - 4, 1), 1e-300)
    return nu, amp, fstat


# ---------------------------------------------------------------------------------- flicker frame


def _runs(mask):
    """[(start, stop)] of the True runs of a 1-D boolean array (stop exclusive)."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    edges = np.flatnonzero(m[1:] != m[:-1])
    return list(zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True))


def _longest_run(mask):
    runs = _runs(mask)
    return max(runs, key=lambda r: r[1] - r[0]) if runs else (0, 0)


def flicker_extent(gray, nu_lo: float):
    """Lit columns and lines of a whole-sensor flicker frame, or None if the frame is not one.

    gray: oriented frame (lines along rows). Columns are lit when their mean over all lines is >=
    LIT_FRACTION of the brightest column's (the mean over lines averages the bands away); lines
    are lit when the running maximum of the lit columns' line mean over one longest band period
    (1 / nu_lo lines, dark bands included) is >= LIT_FRACTION of its maximum. Returns
    ((c0, c1), (l0, l1)) as the longest lit runs (stop exclusive) when both cover >= WHOLE_SENSOR
    of the frame."""
    h, w = gray.shape
    cm = gray.mean(axis=0, dtype=np.float64)
    c0, c1 = _longest_run(cm >= LIT_FRACTION * cm.max())
    if cm.max() <= 0 or c1 - c0 < WHOLE_SENSOR * w:
        return None
    p = gray[:, c0:c1].mean(axis=1, dtype=np.float64)
    win = int(min(max(math.ceil(1.0 / max(nu_lo, 1e-9)), 3), h // 2)) | 1
    pad = np.pad(p, win // 2, mode="edge")
    env = np.lib.stride_tricks.sliding_window_view(pad, win).max(axis=1)
    l0, l1 = _longest_run(env >= LIT_FRACTION * env.max())
    if l1 - l0 < WHOLE_SENSOR * h:
        return None
    return (c0, c1), (l0, l1)


def smooth_fit(P, periods, modulation=None):
    """Smooth envelope E (Z, L) of profiles P (Z, L): least squares of ``P ~ E (1 + modulation)``
    (modulation (Z, L), default 0) with E a :func:`cosine_basis` series of :func:`trend_terms` of
    the band periods (Z,) in the record, too slow to follow the bands."""
    Z, L = P.shape
    n = trend_terms(periods)
    on = (np.arange(int(n.max()))[None, :] < n[:, None]).astype(np.float64)  # (Z, J)
    B = cosine_basis(np.arange(L, dtype=np.float64), np.float64(L), on.shape[1])  # (L, J)
    D = np.broadcast_to(B, (Z,) + B.shape) if modulation is None else B[None] * (1.0 + modulation)[..., None]
    Dt = np.swapaxes(D, 1, 2)
    A = on[:, :, None] * (Dt @ D) * on[:, None, :] + np.eye(on.shape[1])[None] * (1.0 - on)[:, :, None]
    coef = np.linalg.solve(A, on[..., None] * (Dt @ P[..., None]))[..., 0]
    return coef @ B.T


def _relative(P, envelope):
    return P / np.where(np.abs(envelope) > 1e-12, envelope, 1e-12) - 1.0


def _line_means(gray, zones, lines):
    """Line means (Z, L) over each zone's column ranges [(a, b), ...], lines [l0, l1)."""
    l0, l1 = lines
    return np.stack(
        [np.concatenate([gray[l0:l1, a:b] for a, b in rs], axis=1).mean(axis=1, dtype=np.float64) for rs in zones]
    )


def _fit_profiles(P, lines, nu_range, nu_start=None):
    """Fit raw line means P (Z, L) of a flicker frame: the profile is ``E(y) (1 + m(y))`` with a
    smooth envelope E and the periodic band modulation m. Alternating least squares: E from a
    smooth fit of P (the bands' partial period at the record's ends leaks a few % into it), the
    band fit of P / E - 1, then E again given m (no leak) and the final band fit. Without
    a start, the periodogram peak on a coarse envelope."""
    Z, L = P.shape
    T = np.broadcast_to(np.arange(*lines, dtype=np.float64), P.shape)
    W = np.ones_like(P)
    if nu_start is None:
        nu_start = _fft_start(_relative(P, smooth_fit(P, np.full(Z, nu_range[0] * L))), *nu_range)
    periods = np.clip(nu_start, *nu_range) * L
    fit = band_fit(T, _relative(P, smooth_fit(P, periods)), W, nu_start)
    env = smooth_fit(P, periods, fit["periodic"] / np.maximum(1.0 + fit["trend"], 1e-6))
    return band_fit(T, _relative(P, env), W, fit["nu"], iterations=(0, 2))


def _same_tone(a, b):
    """Two strip fits show the same LED frequency: within 4 combined sigma or 1 % (see calibrate.rowtime)."""
    tol = max(4 * math.hypot(a["sigma_nu"], b["sigma_nu"]), 0.01 * max(a["nu"], b["nu"]))
    return abs(a["nu"] - b["nu"]) <= tol


def flicker_bands(gray, nu_range, *, frame: int = 0, min_fstat: float = 25.0, min_depth: float = 0.02):
    """Bands of a whole-sensor flicker frame (oriented gray, any scale), or None if it is not one.

    A strip is banded when its fundamental is significant (F statistic >= min_fstat) and at least
    ``min_depth`` of the mean level (a uniform frame has no noise to compare with)."""
    nu_lo, nu_hi = nu_range
    ext = flicker_extent(gray, nu_lo)
    if ext is None:
        return None
    cols, lines = ext
    n_strips = int(np.clip((cols[1] - cols[0]) // 64, 1, 8))
    edges = np.linspace(cols[0], cols[1], n_strips + 1).round().astype(int)
    strips = list(zip(edges[:-1].tolist(), edges[1:].tolist(), strict=True))
    fit = _fit_profiles(_line_means(gray, [[s] for s in strips], lines), lines, (nu_lo, nu_hi))
    # banded: the fundamental is significant (F statistic of its two parameters, white-noise form)
    fstat = (fit["amplitude"] ** 2 * fit["n_lines"] / 4) / np.maximum(fit["rss"] / fit["dof"], 1e-300)
    # a harmonic series of a long period can follow any one-off bump: >= MIN_PERIODS repeats
    nu_min = max(nu_lo, MIN_PERIODS / (lines[1] - lines[0]))
    ok = (fstat >= min_fstat) & (fit["amplitude"] >= min_depth) & (fit["nu"] >= nu_min) & (fit["nu"] <= nu_hi)
    if ok.sum() < WHOLE_SENSOR * n_strips:
        return None  # the bands do not cover the frame: not a flicker frame
    per = [dict(nu=float(fit["nu"][i]), sigma_nu=float(fit["sigma_nu"][i]), ok=bool(ok[i])) for i in range(n_strips)]
    # zones: runs of adjacent banded strips showing the same frequency
    zones, cur = [], []
    for i, s in enumerate(per):
        if not s["ok"]:
            if cur:
                zones.append(cur)
            cur = []
            continue
        if cur and not _same_tone(per[cur[-1]], s):
            zones.append(cur)
            cur = []
        cur.append(i)
    if cur:
        zones.append(cur)
    if not zones:
        return []
    if len(zones) > 1:  # a strip at a zone boundary sees both LEDs: leave it out where the zone keeps others
        trimmed = []
        for zi, z in enumerate(zones):
            inner = [i for i in z if not ((zi > 0 and i == z[0]) or (zi < len(zones) - 1 and i == z[-1]))]
            trimmed.append(inner or z)
        zones = trimmed
    col_ranges = [[strips[i] for i in z] for z in zones]
    nu0 = np.array([np.median([per[i]["nu"] for i in z]) for z in zones])
    fit = _fit_profiles(_line_means(gray, col_ranges, lines), lines, (nu_lo, nu_hi), nu0)
    return [
        _band("flicker", fit, z, (lines[0], lines[1] - 1), (col_ranges[z][0][0], col_ranges[z][-1][1] - 1), frame)
        for z in range(len(zones))
    ]


def _band(kind, fit, k, lines, across, frame) -> Band:
    """Band k of a :func:`band_fit` result."""
    return Band(
        kind=kind,
        nu=float(fit["nu"][k]),
        sigma_nu=float(fit["sigma_nu"][k]),
        amplitude=float(fit["amplitude"][k]),
        n_lines=int(fit["n_lines"][k]),
        n_harmonics=int(fit["harmonics"][k]),
        lines=(int(lines[0]), int(lines[1])),
        across=(int(across[0]), int(across[1])),
        hac_ratio=float(fit["sigma_nu"][k] / fit["sigma_nu_white"][k]),
        frame=frame,
    )


# ------------------------------------------------------------------------------------ LED regions


def _banded_regions(gray, scale, nu_range, dark, min_led_px, min_depth, min_fstat):
    """The decoder's regions at dark-band length ``dark`` (lines), fitted; returns (fit dict of
    the kept regions' arrays, T, W, records) or None. Kept: significant bands (depth, F statistic)
    of >= MIN_PERIODS_LED periods (a sinusoid of a longer period only follows the disc's
    brightness profile: a dome, glare), whose harmonic fit stays within a quarter period over the
    record of the sinusoid's start (else the harmonics followed the shape of merged regions)."""
    items, recs, _ = measure_regions(gray, dark, min_led_px, scale)
    if not items:
        return None
    T, Y, W = frequency.pad_batch(items)
    nu0, amp, fstat = _start_nu(T, Y, W, *nu_range)
    n = (W > 0).sum(axis=1)
    k = np.flatnonzero((amp >= min_depth) & (fstat >= min_fstat) & (nu0 * n >= MIN_PERIODS_LED))
    if k.size == 0:
        return None
    fit = band_fit(T[k], Y[k], W[k], nu0[k])
    ok = (fit["nu"] * fit["n_lines"] >= MIN_PERIODS_LED) & (np.abs(fit["nu"] - nu0[k]) * fit["n_lines"] <= 0.25)
    if not ok.any():
        return None
    keep = k[ok]
    return {key: v[ok] for key, v in fit.items()}, T[keep], W[keep], [recs[i] for i in keep]


def led_bands(gray, scale, nu_range, *, min_led_px: float = 20.0, frame: int = 0, min_depth=0.05, min_fstat=25.0):
    """Bands of the decoder's bright regions (LED discs) in an oriented frame.

    The decoder merges bright lines across dark gaps up to a half band period; the row time being
    unknown, the first pass allows the longest period of the range, which can merge LEDs stacked
    along the read-out axis; a second pass uses 1.5 half-periods of the lowest band found."""
    nu_lo, _ = nu_range
    dark = min(1.0 / (2 * nu_lo), gray.shape[0] / 8)
    got = _banded_regions(gray, scale, nu_range, dark, min_led_px, min_depth, min_fstat)
    if got is None:
        return []
    dark2 = 0.75 / float(got[0]["nu"].min())
    if dark2 < 0.8 * dark:
        got = _banded_regions(gray, scale, nu_range, dark2, min_led_px, min_depth, min_fstat) or got
    fit, T, W, recs = got
    out = []
    for k, rec in enumerate(recs):
        rows = T[k][W[k] > 0]
        out.append(_band("led", fit, k, (rows.min(), rows.max()), (rec["box"][0], rec["box"][2]), frame))
    return out


def measure_bands(image, nu_range, *, readout_axis: str = "rows", min_led_px: float = 20.0, frame: int = 0):
    """All bands of one image: its LED regions, else (none found: a whole-sensor flicker frame is
    one region cut by every border) the flicker zones.

    nu_range: (lo, hi) cycles per line searched (hi is capped at the line Nyquist limit 0.5)."""
    lo, hi = float(nu_range[0]), min(float(nu_range[1]), 0.5)
    if not 0 < lo < hi:
        raise ValueError(f"nu_range must satisfy 0 < lo < hi <= 0.5, got {nu_range!r}")
    gray, scale = prepare(image, readout_axis)
    leds = led_bands(gray, scale, (lo, hi), min_led_px=min_led_px, frame=frame)
    if leds:
        return leds
    return flicker_bands(np.asarray(gray, np.float32), (lo, hi), frame=frame) or []


# ------------------------------------------------------------------------------- one known frequency


@dataclasses.dataclass(frozen=True)
class RowTimeEstimate:
    row_time_s: float
    sigma_s: float
    n_regions: int
    per_region: list  # [{frame, kind, nu, sigma_nu, row_time_s, ...}] (Band.to_dict + row_time_s)


def estimate_row_time(
    images,
    freq_hz: float,
    *,
    readout_axis: str = "rows",
    row_time_range_s=(2e-6, 2e-4),
    min_led_px: float = 20.0,
) -> RowTimeEstimate:
    """Row time from images (iterable of arrays) whose banded regions all blink at ``freq_hz``.

    Inverse-variance mean of the bands' ``nu / freq_hz``; the sigma is the larger of the combined
    bound and the scatter-based standard error. Several tones, outliers and consistency tests:
    :func:`occjax.calibrate.rowtime.calibrate_row_time`."""
    if not (freq_hz > 0 and math.isfinite(freq_hz)):
        raise ValueError(f"freq_hz must be positive, got {freq_hz!r}")
    t_min, t_max = row_time_range_s
    nu_range = (freq_hz * t_min, min(0.5, freq_hz * t_max))
    per = []
    for i, img in enumerate(images):
        for b in measure_bands(img, nu_range, readout_axis=readout_axis, min_led_px=min_led_px, frame=i):
            per.append({**b.to_dict(), "row_time_s": b.nu / freq_hz})
    if not per:
        raise ValueError(
            f"no banded LED found: is an LED blinking at {freq_hz} Hz in view, and row_time_s in {row_time_range_s}?"
        )
    nu = np.array([p["nu"] for p in per])
    sg = np.maximum(np.array([p["sigma_nu"] for p in per]), 1e-15)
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

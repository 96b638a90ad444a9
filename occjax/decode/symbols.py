"""Symbol decision (f0 / f1 / unknown) with a confidence, and symbol-boundary detection.

Decision: the two hypotheses are sinusoids at ``nu_h = f_h * row_time_s`` (each allowed +-3 % for
row-time and oscillator error). With Gaussian row noise the log-likelihood ratio is
``(RSS_other - RSS_best) / (2 sigma^2)``, ``sigma^2`` the residual variance of the best fit; the
confidence is the posterior ``1 / (1 + exp(-LLR))``. The symbol is unknown when the measured band
frequency is far from both subcarriers (a wrong ``row_time_s`` or not an OCC LED) or the confidence
is below ``min_confidence``, or when the LED image holds less than ``min_periods`` periods of the
lower subcarrier (measured: below ~0.9 period, f0 is misread as f1 at any confidence).

Boundary: the symbol clock is not aligned with the frames, so a symbol change can fall inside an
LED image: rows above the change carry one subcarrier, rows below the other. For every split row
(both parts at least 3/4 of an f0 period long) the two-segment model (f_a above, f_b below, a != b)
is fitted with prefix sums of the normal equations (all splits at once); the region holds a
boundary when the split model beats the single one by more than a BIC penalty and each part on its
own prefers its subcarrier.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .frequency import _centre_rows, block_rss, ls_spectrum

DETUNE = np.array([-0.03, 0.0, 0.03])


@dataclasses.dataclass(frozen=True)
class SymbolDecisions:
    """Per region (K,): symbol in {0, 1, -1}, confidence, boundary flag, split row (crop row,
    NaN if none), symbols above/below the split (-1 if none), rss of the hypotheses (K, 2)."""

    symbol: np.ndarray
    confidence: np.ndarray
    boundary: np.ndarray
    split_row: np.ndarray
    sym_top: np.ndarray
    sym_bottom: np.ndarray
    rss_h: np.ndarray
    llr: np.ndarray


def _sigmoid(x):
    return 0.5 * (1.0 + np.tanh(0.5 * x))


def hypothesis_grid(nus) -> np.ndarray:
    """The detuned frequencies evaluated for each hypothesis, flattened: (H * len(DETUNE),)."""
    nus = np.asarray(nus, np.float64)
    return (nus[:, None] * (1 + DETUNE)[None, :]).ravel()


def hypothesis_rss(T, Y, W, nus, rss_grid=None):
    """Min RSS over the detuned grid around each hypothesis: (K, H). ``rss_grid``: the RSS at
    :func:`hypothesis_grid` already computed (K, H * len(DETUNE))."""
    if rss_grid is None:
        rss_grid, _, _, _ = ls_spectrum(T, Y, W, hypothesis_grid(nus))
    return rss_grid.reshape(rss_grid.shape[0], len(nus), len(DETUNE)).min(axis=2)


def _segment_rss(T, Y, W, nu):
    """RSS of top part [0, j) and bottom part [j, L) for every split j, one frequency.

    Returns top, bottom, top_trend, bottom_trend: (K, L+1) each (index j = rows in the top part);
    the ``_trend`` ones are the fits without the sinusoid.
    """
    K, L = T.shape
    u = _centre_rows(T, W)
    ph = 2 * np.pi * nu * T
    B = np.stack([np.ones_like(T), u, np.cos(ph), np.sin(ph)], axis=-1)  # (K, L, 4)
    BW = B * W[..., None]
    outer = BW[..., :, None] * B[..., None, :]  # (K, L, 4, 4)
    rhs = BW * Y[..., None]
    yy = W * Y * Y
    z4 = np.zeros((K, 1, 4, 4))
    cN = np.concatenate([z4, np.cumsum(outer, axis=1)], axis=1)  # (K, L+1, 4, 4)
    cr = np.concatenate([np.zeros((K, 1, 4)), np.cumsum(rhs, axis=1)], axis=1)
    cy = np.concatenate([np.zeros((K, 1)), np.cumsum(yy, axis=1)], axis=1)
    top, top0, _, _ = block_rss(cN, cr, cy)
    bot, bot0, _, _ = block_rss(cN[:, -1:] - cN, cr[:, -1:] - cr, cy[:, -1:] - cy)
    return top, bot, top0, bot0


def _boundaries(T, Y, W, nu0, nu1, cap_rows, min_part_f):
    """Boundary test (see module docstring) for K regions: boundary, split, s_top, s_bot (K,)."""
    K, L = T.shape
    kk = np.arange(K)
    m = int(np.ceil(0.75 / min(nu0, nu1)))
    # the first and last cap_rows lines are dimmed by blur (the envelope's ends): a short
    # segment there could mimic a partial cycle, so the boundary test leaves them out
    Wb = W
    if cap_rows is not None:
        big = np.where(W > 0, T, np.nan)
        first, last = np.nanmin(big, axis=1), np.nanmax(big, axis=1)
        cr = np.asarray(cap_rows, np.float64)[:, None]
        Wb = np.where((T >= first[:, None] + cr) & (T <= last[:, None] - cr), W, 0.0)
    n = (Wb > 0).sum(axis=1).astype(np.float64)
    t0, b0, tt, bt = _segment_rss(T, Y, Wb, nu0)
    t1, b1, _, _ = _segment_rss(T, Y, Wb, nu1)
    cnt = np.concatenate([np.zeros((K, 1)), np.cumsum(Wb > 0, axis=1)], axis=1)  # rows in top part
    valid = (cnt >= m) & (n[:, None] - cnt >= m)
    s01 = np.where(valid, t0 + b1, np.inf)  # f0 above, f1 below
    s10 = np.where(valid, t1 + b0, np.inf)
    both = np.stack([s01, s10], axis=1)  # (K, 2, L+1)
    flat = both.reshape(K, -1).argmin(axis=1)
    order, j = np.divmod(flat, L + 1)
    rss_split = both.reshape(K, -1)[kk, flat]
    finite = np.isfinite(rss_split)
    rss_single = np.minimum(t0[:, -1], t1[:, -1])
    s2s = np.maximum(rss_split / np.maximum(n - 9, 1), 1e-12)
    gain = (rss_single - np.where(finite, rss_split, rss_single)) / (2 * s2s)
    penalty = 2.5 * np.log(np.maximum(n, 2)) + 3.0
    jj = np.where(finite, j, 0)
    # each part alone must prefer its own subcarrier
    llr_top = np.where(order == 0, t1[kk, jj] - t0[kk, jj], t0[kk, jj] - t1[kk, jj]) / (2 * s2s)
    llr_bot = np.where(order == 0, b0[kk, jj] - b1[kk, jj], b1[kk, jj] - b0[kk, jj]) / (2 * s2s)
    # ... and hold real bands at it (F test against the trend-only fit of that part)
    f_top = (tt[kk, jj] - np.where(order == 0, t0[kk, jj], t1[kk, jj])) / (2 * s2s)
    f_bot = (bt[kk, jj] - np.where(order == 0, b1[kk, jj], b0[kk, jj])) / (2 * s2s)
    # ... and, scale-free (at high SNR the likelihood tests see any model mismatch, e.g. the
    # 2 f0 = f1 harmonic a tone curve puts into f0 bands), its subcarrier explains most of the
    # part's band variance and clearly more than the other one does
    tc = np.where(order == 0, t0[kk, jj], t1[kk, jj])
    to = np.where(order == 0, t1[kk, jj], t0[kk, jj])
    bc = np.where(order == 0, b1[kk, jj], b0[kk, jj])
    bo = np.where(order == 0, b0[kk, jj], b1[kk, jj])
    ttj, btj = np.maximum(tt[kk, jj], 1e-15), np.maximum(bt[kk, jj], 1e-15)
    r2_ok = (1 - tc / ttj > 0.5) & ((to - tc) / ttj > 0.25) & (1 - bc / btj > 0.5) & ((bo - bc) / btj > 0.25)
    boundary = (
        finite
        & (gain > penalty)
        & (llr_top > 3.0)
        & (llr_bot > 3.0)
        & (f_top > min_part_f)
        & (f_bot > min_part_f)
        & r2_ok
    )
    # split row in crop coordinates: between the last top row and the first bottom row
    idx = np.minimum(np.maximum(jj, 1), L - 1)
    rows_sorted = T
    split = np.where(boundary, 0.5 * (rows_sorted[kk, idx - 1] + rows_sorted[kk, idx]), np.nan)
    s_top = np.where(boundary, np.where(order == 0, 0, 1), -1)
    s_bot = np.where(boundary, np.where(order == 0, 1, 0), -1)
    return boundary, split, s_top, s_bot


def decide(
    T,
    Y,
    W,
    nu0: float,
    nu1: float,
    nu_peak,
    rss_peak,
    *,
    tolerance: float = 0.15,
    min_confidence: float = 0.9,
    detect_boundaries: bool = True,
    min_part_f: float = 10.0,
    min_periods: float = 0.9,
    rss_grid=None,
    cap_rows=None,
    rss0=None,
    skip_r2: float = 0.9,
) -> SymbolDecisions:
    """Batched decisions for K regions (see module docstring). nu0/nu1: subcarriers in cycles/row."""
    K, L = T.shape
    n = (W > 0).sum(axis=1).astype(np.float64)
    rss_h = hypothesis_rss(T, Y, W, [nu0, nu1], rss_grid)
    sigma2 = np.maximum(np.minimum(rss_peak, rss_h.min(axis=1)) / np.maximum(n - 4, 1), 1e-12)
    best = np.argmin(rss_h, axis=1)
    kk = np.arange(K)
    llr = (rss_h[kk, 1 - best] - rss_h[kk, best]) / (2 * sigma2)
    conf = _sigmoid(llr)
    nu_best = np.where(best == 1, nu1, nu0)
    # a record of N lines resolves frequency to ~1/N cycle/line: widen the tolerance for short ones
    tol = np.maximum(tolerance, 0.4 / np.maximum(n * nu_best, 1e-9))
    near = np.abs(nu_peak / nu_best - 1) < tol
    # below one period of the lower subcarrier a partial f0 cycle fits f1 as well: not resolvable
    resolvable = n * min(nu0, nu1) >= min_periods
    symbol = np.where(near & resolvable & (conf >= min_confidence), best, -1)
    r2 = None
    if rss0 is not None:
        r2 = 1.0 - rss_h.min(axis=1) / np.maximum(np.asarray(rss0, np.float64), 1e-15)
        # a record too short for the boundary test (both parts need 3/4 of an f0 period) may hold
        # both subcarriers, which one sinusoid then fits wrongly and confidently (its residual is
        # its own sigma): decide there only if the chosen subcarrier explains >= skip_r2 of the
        # band variance (robustness sweep, 40 px LEDs with a boundary: wrong ones R^2 0.58-0.89,
        # clean ones >= 0.94)
        short = n < 2 * math.ceil(0.75 / min(nu0, nu1))
        symbol = np.where(short & (r2 < skip_r2), -1, symbol)

    boundary = np.zeros(K, bool)
    split = np.full(K, np.nan)
    s_top = np.full(K, -1)
    s_bot = np.full(K, -1)
    if detect_boundaries and K:
        # a region that one subcarrier explains to > 90 % (R^2 against the trend) holds no boundary
        # worth splitting: at most a short end part, whose rows do not change the region's symbol
        if r2 is not None:
            sel = np.nonzero(r2 < skip_r2)[0]
        else:
            sel = kk
        if sel.size:
            cap = None if cap_rows is None else np.asarray(cap_rows, np.float64)[sel]
            b, sp, st, sb = _boundaries(T[sel], Y[sel], W[sel], nu0, nu1, cap, min_part_f)
            boundary[sel], split[sel], s_top[sel], s_bot[sel] = b, sp, st, sb
        symbol = np.where(boundary, -1, symbol)
    return SymbolDecisions(
        symbol.astype(np.int64), conf, boundary, split, s_top.astype(np.int64), s_bot.astype(np.int64), rss_h, llr
    )

"""Band profile of a region and its least-squares spectrum along the readout axis.

Profile (built in :mod:`occjax.decode.measure`): the mean of each line over the disc interior,
minus the background, divided by the disc's level (the envelope), so 1 means fully on for the
whole exposure. Lines are time samples ``t = y * row_time_s``.

Spectrum: for each trial frequency ``nu`` (cycles per row, ``nu = f * row_time_s``) the weighted
least-squares fit of ``a + b u + c cos(2 pi nu y) + d sin(2 pi nu y)`` (``u`` the centred row, the
linear term absorbs vignetting and blur at the ends). The drop in residual against the
``a + b u`` fit is the band power. Unlike an FFT this handles a short record (an LED image holds
2-20 periods) without leakage from the record's ends, needs no window, works on any frequency
grid and with per-row weights (rows carry different pixel counts), and the residual gives the
noise level for the symbol likelihoods. The peak is refined by parabolic interpolation.
See ``docs/decoder.md`` for the measurement against stripe-width counting.

All functions are batched over K regions padded to a common length L (weight 0 on padding).
"""

from __future__ import annotations

import functools
import threading

import numpy as np

_SCRATCH = threading.local()  # per thread: one float64 block that ls_spectrum's (K, G, L) arrays reuse


def _scratch(shape) -> tuple:
    """Four float64 and two float32 arrays of ``shape``, views of one block kept per thread.

    A (K, G, L) temporary of a tone recording's spectrum is ~250 kB, above glibc's mmap
    threshold: each fresh one is mapped, page-faulted and unmapped again, which cost more than the
    arithmetic (docs/performance.md, round 6). The caller must not keep the
    arrays past its next call."""
    n = int(np.prod(shape))
    buf = getattr(_SCRATCH, "buf", None)
    if buf is None or buf.size < 5 * n:
        buf = _SCRATCH.buf = np.empty(5 * n)
    f64 = [buf[i * n : (i + 1) * n].reshape(shape) for i in range(4)]
    f32 = buf[4 * n : 5 * n].view(np.float32)
    return (*f64, f32[:n].reshape(shape), f32[n:].reshape(shape))


def pad_batch(items):
    """[(rows, profile, weight)] -> T, Y, W arrays (K, L) zero-padded."""
    K = len(items)
    L = max([len(r) for r, _, _ in items] + [1])
    T = np.zeros((K, L))
    Y = np.zeros((K, L))
    W = np.zeros((K, L))
    for k, (r, p, w) in enumerate(items):
        T[k, : len(r)] = r
        Y[k, : len(r)] = p
        W[k, : len(r)] = w
    return T, Y, W


def _centre_rows(T, W):
    wsum = np.maximum(W.sum(axis=1, keepdims=True), 1e-12)
    mu = (T * W).sum(axis=1, keepdims=True) / wsum
    half = np.maximum(np.abs(np.where(W > 0, T - mu, 0.0)).max(axis=1, keepdims=True), 1.0)
    return (T - mu) / half


def block_rss(N, r, yy, ridge: float = 1e-9):
    """RSS of the weighted LS fit on basis [1, u, cos, sin] from its normal equations, by 2x2
    block elimination (closed-form 2x2 inverses: no batched LAPACK calls, exact for 4x4).

    N: (..., 4, 4) normal matrix, r: (..., 4) right-hand side, yy: (...) weighted sum of y^2.
    Returns rss, rss_trend (fit with [1, u] only), beta_cos, beta_sin.
    """
    # trend block [[a, b], [b, d]], cross block B (trend x [cos, sin]), sinusoid block N22, N23, N33
    a, b, d = N[..., 0, 0], N[..., 0, 1], N[..., 1, 1]
    B00, B01, B10, B11 = N[..., 0, 2], N[..., 0, 3], N[..., 1, 2], N[..., 1, 3]
    N22, N23, N33 = N[..., 2, 2], N[..., 2, 3], N[..., 3, 3]
    ra0, ra1, r2, r3 = r[..., 0], r[..., 1], r[..., 2], r[..., 3]
    t = ridge * (a + d) + 1e-30
    a, d = a + t, d + t
    det = a * d - b * b
    xa0, xa1 = (d * ra0 - b * ra1) / det, (a * ra1 - b * ra0) / det
    q = ra0 * xa0 + ra1 * xa1
    Z00, Z10 = (d * B00 - b * B10) / det, (a * B10 - b * B00) / det
    Z01, Z11 = (d * B01 - b * B11) / det, (a * B11 - b * B01) / det
    S00 = N22 - (B00 * Z00 + B10 * Z10)
    S01 = N23 - (B00 * Z01 + B10 * Z11)
    S11 = N33 - (B01 * Z01 + B11 * Z11)
    t = ridge * (S00 + S11) + 1e-30
    S00, S11 = S00 + t, S11 + t
    g0 = r2 - (B00 * xa0 + B10 * xa1)
    g1 = r3 - (B01 * xa0 + B11 * xa1)
    dS = S00 * S11 - S01 * S01
    bc, bs = (S11 * g0 - S01 * g1) / dS, (S00 * g1 - S01 * g0) / dS
    rss_trend = np.maximum(yy - q, 0.0)
    return np.maximum(rss_trend - (g0 * bc + g1 * bs), 0.0), rss_trend, bc, bs


def _cos_sin(cycles):
    """cos, sin of 2 pi cycles (float64 out). The phase is reduced to [-1/2, 1/2] cycle in float64,
    the functions are evaluated in float32 (abs error <= 1e-7, about 20x faster than float64 here,
    and far below the profile noise, ~1e-3): the basis of the fit, which itself runs in float64."""
    r = ((2 * np.pi) * (cycles - np.rint(cycles))).astype(np.float32)
    return np.cos(r).astype(np.float64), np.sin(r).astype(np.float64)


def spectrum_setup(T, W, Y):
    """Per-batch constants of :func:`ls_spectrum` (independent of the trial frequencies): the trend
    basis [1, u] made orthonormal in the weighted inner product (q0 constant, q1 along the centred
    row), the profile's residual y' about its trend fit, that residual's weighted sum of squares
    (K, 1), and the measured lines per region (K,)."""
    u = _centre_rows(T, W)
    sw = np.maximum(W.sum(1, keepdims=True), 1e-300)
    q0 = 1.0 / np.sqrt(sw)
    wu = W * u
    ub = wu.sum(1, keepdims=True) / sw
    uc = u - ub
    nu2 = (W * uc * uc).sum(1, keepdims=True)
    q1 = np.where(nu2 > 0, uc / np.sqrt(np.where(nu2 > 0, nu2, 1.0)), 0.0)
    wy = W * Y
    yr = Y - q0 * (q0 * wy.sum(1, keepdims=True)) - q1 * (q1 * wy).sum(1, keepdims=True)
    base = np.empty(u.shape + (3,))  # (K, L, 3): q0, q1, y'
    base[..., 0], base[..., 1], base[..., 2] = q0, q1, yr
    return base, (W * yr * yr).sum(1, keepdims=True), (W > 0).sum(axis=1)


def ls_spectrum(T, Y, W, nu, setup=None):
    """Weighted LS sinusoid fit at each frequency.

    T, Y, W: (K, L); nu: (G,) or (K, G) cycles/row; setup: :func:`spectrum_setup` (T, W, Y) if
    already computed for this batch.
    Returns rss (K, G), rss0 (K,), amplitude (K, G) (in profile units), n_rows (K,).

    With the trend basis orthonormal (q0, q1) and y' the profile's trend residual, the sinusoid
    block after eliminating the trend is S = N_cs - P^T P (P: the cos/sin projections on q0, q1),
    its right-hand side the projections of cos/sin on y', and rss = rss_trend - g^T S^-1 g.
    """
    nu = np.asarray(nu, np.float64)
    base, rss0, n_rows = spectrum_setup(T, W, Y) if setup is None else setup
    nu3 = nu[None, :, None] if nu.ndim == 1 else nu[:, :, None]
    # _cos_sin(nu T) and the weighted cos, sin in reused buffers (the same operations, in place)
    K, L = T.shape
    cyc, c, wc, ws, r32, f32 = _scratch((K, nu3.shape[1], L))
    np.multiply(nu3, T[:, None, :], out=cyc)  # (K, G, L) cycles
    np.rint(cyc, out=c)
    np.subtract(cyc, c, out=cyc)
    np.multiply(2 * np.pi, cyc, out=cyc)
    np.copyto(r32, cyc, casting="same_kind")
    np.cos(r32, out=f32)
    np.copyto(c, f32)
    np.sin(r32, out=f32)
    s = cyc
    np.copyto(s, f32)
    np.multiply(c, W[:, None, :], out=wc)
    np.multiply(s, W[:, None, :], out=ws)
    pc = np.matmul(wc, base)  # (K, G, 3): sum w c q0, sum w c q1, sum w c y'
    ps = np.matmul(ws, base)
    c0, c1, g0 = pc[..., 0], pc[..., 1], pc[..., 2]
    s0, s1, g1 = ps[..., 0], ps[..., 1], ps[..., 2]
    S00 = np.einsum("kgl,kgl->kg", wc, c) - c0 * c0 - c1 * c1
    S11 = np.einsum("kgl,kgl->kg", ws, s) - s0 * s0 - s1 * s1
    S01 = np.einsum("kgl,kgl->kg", wc, s) - c0 * s0 - c1 * s1
    t = 1e-9 * (S00 + S11) + 1e-30
    S00 += t
    S11 += t
    dS = S00 * S11 - S01 * S01
    bc, bs = (S11 * g0 - S01 * g1) / dS, (S00 * g1 - S01 * g0) / dS
    return np.maximum(rss0 - (g0 * bc + g1 * bs), 0.0), rss0[:, 0], np.hypot(bc, bs), n_rows


def frequency_grid(nu_lo: float, nu_hi: float, n_rows_max: int, oversample: float = 4.0) -> np.ndarray:
    """Grid over [nu_lo, nu_hi] cycles/row with spacing 1/(oversample * n_rows_max).

    Cached (a recording asks for the same few grids every frame); the array is read-only."""
    return _grid(float(nu_lo), float(nu_hi), int(n_rows_max), float(oversample))


@functools.lru_cache(maxsize=256)
def _grid(nu_lo: float, nu_hi: float, n_rows_max: int, oversample: float) -> np.ndarray:
    nu_hi = min(nu_hi, 0.5)
    step = 1.0 / (oversample * max(n_rows_max, 8))
    n = max(3, int(np.ceil((nu_hi - nu_lo) / step)) + 1)
    g = np.linspace(nu_lo, nu_hi, n)
    g.flags.writeable = False
    return g


_FINE = np.linspace(-1.0, 1.0, 5)[None, :]  # refinement offsets (in half-steps)


def peak_frequency(T, Y, W, nu_grid, extra=None, refine_passes: int = 1):
    """Band-power peak per region: grid maximum, parabola through its neighbours, then
    ``refine_passes`` local passes (5 points spanning +-half the previous step, parabola again).

    extra: (E,) more frequencies evaluated in the same batched call (e.g. the symbol hypotheses).
    Returns nu_peak (K,), rss_peak (K,), rss0 (K,), amp_peak (K,), n_rows (K,) [, rss_extra (K, E)].
    """
    G = len(nu_grid)
    allnu = nu_grid if extra is None else np.concatenate([nu_grid, np.asarray(extra, np.float64)])
    setup = spectrum_setup(T, W, Y)
    rss_all, rss0, amp_all, n_rows = ls_spectrum(T, Y, W, allnu, setup)
    rss, amp = rss_all[:, :G], amp_all[:, :G]
    power = rss0[:, None] - rss
    k = np.arange(rss.shape[0])
    i = np.minimum(np.maximum(np.argmax(power, axis=1), 1), G - 2)  # (np.clip costs 4x more here)
    p0, p1, p2 = power[k, i - 1], power[k, i], power[k, i + 1]
    den = p0 - 2 * p1 + p2
    off = np.where(den < 0, 0.5 * (p0 - p2) / np.where(den < 0, den, -1.0), 0.0)
    off = np.minimum(np.maximum(off, -0.5), 0.5)
    step = nu_grid[1] - nu_grid[0]
    nu_peak = nu_grid[i] + off * step
    rss_p, amp_p = rss[k, i], amp[k, i]
    span = 0.5 * step
    for _ in range(refine_passes):
        fine = nu_peak[:, None] + _FINE * span
        rss_f, _, amp_f, _ = ls_spectrum(T, Y, W, fine, setup)
        pf = rss0[:, None] - rss_f
        jb = np.argmax(pf, axis=1)
        rss_p, amp_p = rss_f[k, jb], amp_f[k, jb]
        j = np.minimum(np.maximum(jb, 1), 3)
        q0, q1, q2 = pf[k, j - 1], pf[k, j], pf[k, j + 1]
        den = q0 - 2 * q1 + q2
        off = np.where(den < 0, 0.5 * (q0 - q2) / np.where(den < 0, den, -1.0), 0.0)
        nu_peak = fine[k, j] + np.minimum(np.maximum(off, -1), 1) * (0.5 * span)
        span *= 0.25
    if extra is None:
        return nu_peak, rss_p, rss0, amp_p, n_rows
    return nu_peak, rss_p, rss0, amp_p, n_rows, rss_all[:, G:]


def frequency_sigma(T, W, rss, amp, n_rows):
    """Cramer-Rao standard deviation of the peak frequency (cycles/line), (K,): for
    ``a + b u + A cos(2 pi nu t + phi)`` with independent line errors of variance sigma^2 / w
    (sigma^2 = rss / (n - 5)), the Fisher information of nu is
    ``2 pi^2 A^2 sum w (t - t_mean)^2 / sigma^2`` (t centred, where nu and phi decouple). The
    residual holds the square wave's harmonics and any model error, so this is conservative for
    clean bands and honest for distorted ones."""
    sw = np.maximum(W.sum(1), 1e-300)
    tm = (W * T).sum(1) / sw
    s_tt = (W * (T - tm[:, None]) ** 2).sum(1)
    s2 = rss / np.maximum(n_rows - 5, 1)
    return np.sqrt(s2 / np.maximum(2 * np.pi**2 * amp**2 * s_tt, 1e-300))


def residual_lag1(T, Y, W, nu):
    """Lag-1 autocorrelation of the residual of the ``a + b u + c cos + d sin`` weighted
    least-squares fit at ``nu`` (K,) cycles/line, per region (K,), relative to white noise's.

    Residuals are whitened by the line weights (``sqrt(w) (y - fit)``); only pairs of
    consecutive lines count. A sinusoid fitted to a clipped, blurred square wave leaves a smooth
    misfit (its harmonics, the clipped plateaus), strongly correlated along the lines. The fit
    itself anti-correlates the residuals of white noise: with the hat matrix ``H`` (p = 4
    columns), ``E[sum e_t e_t+1] / E[sum e_t^2] = rho_0 = -sum_t H_t,t+1 / (n - p)`` (about
    ``-p / n`` for a smooth design, -0.25 on 20 lines), so the raw estimate ``r`` is mapped to
    ``(r - rho_0) / (1 - rho_0)``: 0 for white noise, 1 for a misfit smooth over the record."""
    nu = np.asarray(nu, np.float64)
    u = _centre_rows(T, W)
    c, s = _cos_sin(nu[:, None] * T)
    sw = np.sqrt(W)
    B = np.stack([sw, sw * u, sw * c, sw * s], axis=-1)  # (K, L, 4)
    N = np.einsum("kli,klj->kij", B, B)
    N += (1e-9 * np.trace(N, axis1=1, axis2=2) + 1e-30)[:, None, None] * np.eye(4)
    beta = np.linalg.solve(N, np.einsum("kli,kl->ki", B, sw * Y)[..., None])[..., 0]
    e = sw * Y - np.einsum("kli,ki->kl", B, beta)
    adj = (np.diff(T, axis=1) == 1) & (W[:, 1:] > 0) & (W[:, :-1] > 0)
    num = (e[:, 1:] * e[:, :-1] * adj).sum(axis=1)
    r = num / np.maximum((e * e).sum(axis=1), 1e-300)
    NiB = np.linalg.solve(N, np.swapaxes(B[:, 1:], 1, 2))  # (K, 4, L-1): N^-1 B_t+1^T
    h_adj = (np.einsum("kli,kil->kl", B[:, :-1], NiB) * adj).sum(axis=1)  # sum_t H_t,t+1
    n = (W > 0).sum(axis=1)
    rho0 = np.clip(-h_adj / np.maximum(n - 4, 1), -0.9, 0.0)
    return (r - rho0) / (1 - rho0)


def stripe_count_frequency(y_profile: np.ndarray) -> float:
    """Baseline estimator (the paper's stripe-width idea): mean spacing of rising mid-level crossings.

    Returns cycles/row (NaN if fewer than two crossings). Used by the benchmark comparison only.
    """
    p = np.asarray(y_profile, np.float64)
    if p.size < 4:
        return float("nan")
    mid = 0.5 * (p.max() + p.min())
    s = p - mid
    idx = np.nonzero((s[:-1] < 0) & (s[1:] >= 0))[0]
    if idx.size < 2:
        return float("nan")
    xs = idx + (-s[idx]) / (s[idx + 1] - s[idx])
    return float((len(xs) - 1) / (xs[-1] - xs[0]))

"""Band profile over the whole extent of an LED's light: the core and its halo.

Lens glare and scatter spread each LED's light far beyond its disc (on phone photos over
130-300 lines around a 40 px disc). Every pixel of a line is exposed over the same interval, so
the light that reaches pixel (x, y) from the LED is ``H(rho) m(y)``: the unmodulated footprint
(PSF * disc, a function of the distance rho to the LED's centre) times the exposure-integrated
modulation of line y. Every lit line of the halo therefore carries that line's modulation, and
the halo holds many more periods of the subcarrier than the core alone.

Per LED (oriented frame, readout down the rows):

1. *Does the light reach beyond the core?* The annulus just outside the disc (``rho`` from
   ``R + delta``, ``delta = max(5, 0.2 R)`` px, past the core's own blur) is tested for the
   LED's modulation: its line means, regressed on the core profile over the core's lines, must
   follow it (t > 5). Ambient light, a neighbour's disc or a steady lamp do not.
2. *How far?* Ring means of the time-averaged light above the background, outward in steps,
   until two consecutive rings are within 3 standard errors of the background.
3. *The modulation of every line*: the separable model ``I - bg = H(rho) m(y)`` fitted by
   alternating least squares (``H`` per 1-px ring, ``m`` per line), starting from ``H = amp`` on
   the disc and the ring means divided by the core's mean modulation outside it; ``H`` is fixed
   to ``amp`` inside the disc (so ``m = 1`` is fully on, as in the core profile), clipped pixels
   (a clipped value only bounds ``H m`` from below) and pixels nearer another LED (distance to
   its rim less than twice the distance to ours) or inside another bright region are left out.
   The local background just outside the extent is subtracted first (a constant offset would
   reach m(y) as offset / H, largest on the outermost lines).
4. *Line weights*: the inverse variance of m(y) about one sinusoid, i.e. its measurement noise
   (pixel variance ``a + b H + c H^2`` fitted to the separable model's residuals: read and
   quantisation noise, shot noise, non-separability; divided by ``sum_x H^2``) plus the
   waveform's own misfit to a sinusoid (a square wave's harmonics, clipping), which is the same
   on every line in units of m. Without the second term the bright core lines outweigh the halo
   by their photon count although the sinusoid model, not the noise, limits them (on renders
   with glare the estimate then stays at the short core's bias, 2-4 %).
"""

from __future__ import annotations

import math

import numpy as np

from . import frequency

T_MIN = 5.0  # t statistic of the annulus' modulation for "the light reaches beyond the core"
N_ALS = 3


def _delta(R: float) -> float:
    return max(5.0, 0.2 * R)


def _window(gray, cx, cy, rho, step):
    """Pixels of the oriented frame within ``rho`` of (cx, cy): every line, every ``step``-th
    column. Returns (values float64, x, y) flat, inside the frame."""
    h, w = gray.shape
    y0, y1 = max(0, int(math.floor(cy - rho))), min(h, int(math.ceil(cy + rho)) + 1)
    x0, x1 = max(0, int(math.floor(cx - rho))), min(w, int(math.ceil(cx + rho)) + 1)
    xs = np.arange(x0, x1, step)
    ys = np.arange(y0, y1)
    V = gray[y0:y1, x0:x1:step].astype(np.float64)
    X, Y = np.meshgrid(xs.astype(np.float64), ys.astype(np.float64))
    return V, X, Y


def _excluded(X, Y, k, centres, radii, boxes):
    """Pixels the LED k does not own: nearer another LED's rim than half their distance to k's
    rim (or inside its disc), or inside another bright region's box. Only the LEDs and boxes that
    can reach the window are evaluated."""
    cx, cy = centres[k]
    dk = np.hypot(X - cx, Y - cy) - radii[k]
    reach = float(dk.max()) + radii[k]  # the window's radius about the centre
    out = np.zeros(X.shape, bool)
    dk2 = 2.0 * np.maximum(dk, 0.0)
    for j, ((jx, jy), r) in enumerate(zip(centres, radii, strict=True)):
        if j != k and math.hypot(jx - cx, jy - cy) < 3.0 * reach + r:
            dj = np.hypot(X - jx, Y - jy) - r
            out |= (dj < dk2) | (dj < _delta(r))
    x_lo, x_hi, y_lo, y_hi = X[0, 0], X[0, -1], Y[0, 0], Y[-1, 0]
    for x0, y0, x1, y1 in boxes:
        if x0 <= x_hi and x1 > x_lo and y0 <= y_hi and y1 > y_lo:
            out |= (X >= x0) & (X < x1) & (Y >= y0) & (Y < y1)
    return out


_COS, _SIN = (
    np.cos(np.linspace(0.0, 2 * np.pi, 48, endpoint=False)),
    np.sin(np.linspace(0.0, 2 * np.pi, 48, endpoint=False)),
)


def _annulus_lit(gray, scale, cx, cy, r0, r1, bg, q) -> bool:
    """Is the time-averaged light on a sparse sample of the annulus r0..r1 (3 circles of 48
    points) more than 3 standard errors above the background? A cheap first test: without
    light there, there is no halo to measure."""
    h, w = gray.shape
    rr = np.array([r0, 0.5 * (r0 + r1), r1])[:, None]
    xs = np.rint(cx + rr * _COS).astype(np.int64).ravel()
    ys = np.rint(cy + rr * _SIN).astype(np.int64).ravel()
    inside = (xs >= 0) & (xs < w) & (ys >= 0) & (ys < h)
    if inside.sum() < 16:
        return False
    v = gray[ys[inside], xs[inside]].astype(np.float64) * scale - bg
    se = math.sqrt(max(float(v.var()), q * q) / v.size)
    return float(v.mean()) > 3.0 * se


def annulus_lit(gray, scale, centres, radii, bg) -> np.ndarray:
    """:func:`_annulus_lit` of every LED's annulus (the one :func:`halo_profile` tests), (K,) bool:
    the LEDs whose 144 sample points all lie in the frame in one array (row reductions: the same
    sums as one LED alone), the others one by one. centres (K, 2), radii (K,) oriented px."""
    h, w = gray.shape
    K = len(radii)
    out = np.zeros(K, bool)
    if K == 0:
        return out
    q = scale / math.sqrt(12.0) if gray.dtype.kind in "ui" else 1e-4
    c = np.asarray(centres, np.float64).reshape(K, 2)
    R = np.asarray(radii, np.float64)
    d = np.maximum(5.0, 0.2 * R)
    r0, r1 = R + d, R + (d + np.maximum(4.0, 0.25 * R))  # (as halo_profile: R + ann)
    rr = np.stack([r0, 0.5 * (r0 + r1), r1], axis=1)[:, :, None]  # (K, 3, 1)
    xs = np.rint(c[:, 0, None, None] + rr * _COS).astype(np.int64).reshape(K, -1)
    ys = np.rint(c[:, 1, None, None] + rr * _SIN).astype(np.int64).reshape(K, -1)
    whole = ((xs >= 0) & (xs < w) & (ys >= 0) & (ys < h)).all(axis=1) & (R > 0)
    if whole.any():
        v = gray[ys[whole], xs[whole]].astype(np.float64) * scale - bg  # (k, 144)
        se = np.sqrt(np.maximum(v.var(axis=1), q * q) / v.shape[1])
        out[whole] = v.mean(axis=1) > 3.0 * se
    for k in np.flatnonzero(~whole & (R > 0)).tolist():
        out[k] = _annulus_lit(gray, scale, c[k, 0], c[k, 1], r0[k], r1[k], bg, q)
    return out


def _line_stats(yi, v, w, n_lines):
    """Per-line weighted sums: (sum w v, sum w) over pixels with line index yi."""
    return np.bincount(yi, weights=w * v, minlength=n_lines), np.bincount(yi, weights=w, minlength=n_lines)


def _misfit(t, y, ok, noise, nu):
    """Variance of a line's modulation about the best sinusoid + trend beyond its noise, (scalar):
    ``max(0, mean((r^2 - noise) / noise) / mean(1 / noise))``, r the residual of the fit at the
    band frequency (searched near ``nu``, cycles/line)."""
    t, y, w = t[ok].astype(np.float64), y[ok], 1.0 / noise[ok]
    if t.size < 8:
        return 0.0
    T, Y, W = t[None], y[None], w[None]
    grid = np.linspace(0.7 * nu, min(1.3 * nu, 0.5), 61)
    rss, _, _, _ = frequency.ls_spectrum(T, Y, W, grid)
    nu_b = grid[int(np.argmin(rss[0]))]
    u = (t - t.mean()) / max(float(np.ptp(t)), 1.0)
    B = np.stack([np.ones_like(t), u, np.cos(2 * np.pi * nu_b * t), np.sin(2 * np.pi * nu_b * t)], axis=1)
    sw = np.sqrt(w)
    coef = np.linalg.lstsq(B * sw[:, None], y * sw, rcond=None)[0]
    r2 = (y - B @ coef) ** 2
    return max(0.0, float(np.sum(w * (r2 * w - 1.0)) / np.sum(w * w)))


def halo_profile(gray, scale, k, centres, radii, amps, bg, core, nu, *, boxes=(), clip=None, max_radii=8.0, lit=None):
    """Whole-extent band profile of LED k, or None when its light does not reach beyond the core.

    gray: oriented native frame, ``gray * scale`` in [0, 1]; centres (K, 2), radii (K,), amps (K,)
    full-frame oriented px / disc levels above ``bg``; core: (rows, profile, weight) of the core
    profile; boxes: other bright regions (x0, y0, x1, y1) to leave out; clip: the saturation
    level (scaled), None = the dtype's maximum; lit: the annulus test's answer when the caller
    made it for several LEDs at once (:func:`annulus_lit`), None = test here.
    Returns dict(rows, profile, weight (L,), rho_max, lines (first, last, count)).
    """
    cx, cy = centres[k]
    R, amp = float(radii[k]), float(amps[k])
    if amp <= 0 or R <= 0:
        return None
    q = scale / math.sqrt(12.0) if gray.dtype.kind in "ui" else 1e-4  # quantisation noise floor
    d = _delta(R)
    ann = d + max(4.0, 0.25 * R)
    if not (_annulus_lit(gray, scale, cx, cy, R + d, R + ann, bg, q) if lit is None else lit):
        return None  # (the common case without glare, for a few microseconds)
    if clip is None:
        clip = (np.iinfo(gray.dtype).max * scale if gray.dtype.kind in "ui" else 1.0) * (1 - 1e-3)
    rows_c, prof_c, w_c = (np.asarray(a, np.float64) for a in core)
    if rows_c.size < 4:
        return None
    # 1. the annulus outside the disc, over the core's lines: does it follow the core's modulation?
    step = max(1, int(R // 24))
    V, X, Y = _window(gray, cx, cy, R + ann, step)
    rho = np.hypot(X - cx, Y - cy)
    own = ~_excluded(X, Y, k, centres, radii, boxes)
    y_first = int(rows_c[0])
    sel = own & (rho >= R + d) & (rho < R + ann) & (V * scale < clip)
    yi = (Y - y_first).astype(np.int64)
    sel &= (yi >= 0) & (yi <= int(rows_c[-1]) - y_first)
    if sel.sum() < 20:
        return None
    n_lines = int(rows_c[-1]) - y_first + 1
    s, c = _line_stats(yi[sel], V[sel] * scale - bg, np.ones(int(sel.sum())), n_lines)
    idx = (rows_c - y_first).astype(np.int64)
    a_line, n_line = s[idx], c[idx]
    use = n_line > 0
    if use.sum() < 4:
        return None
    a_mean = a_line[use] / n_line[use]
    u = rows_c[use] - rows_c[use].mean()
    u = u / max(float(np.abs(u).max()), 1.0)
    # a(y) = c0 + c1 u + c2 u^2 + beta m_core(y): the quadratic absorbs a smooth neighbour
    # (ambient light, a lamp's footprint); beta is the share of the core's modulation
    B = np.stack([np.ones_like(u), u, u * u, prof_c[use]], axis=1)
    sw = np.sqrt(n_line[use])
    coef, *_ = np.linalg.lstsq(B * sw[:, None], a_mean * sw, rcond=None)
    res = (a_mean - B @ coef) * sw
    s2 = float(res @ res) / max(int(use.sum()) - 4, 1)
    cov = np.linalg.pinv((B * sw[:, None]).T @ (B * sw[:, None]))
    beta = float(coef[3])
    t = beta / math.sqrt(max(s2 * float(cov[3, 3]), 1e-300))
    if not (beta > 0 and t > T_MIN):
        return None
    # 2. extent: ring means of the time-averaged light, outward until two rings hold no light
    m_bar = float(np.average(prof_c, weights=np.maximum(w_c, 1e-12)))
    rho_s = max_radii * R + 20.0
    step = max(1, int(rho_s // 96))
    V, X, Y = _window(gray, cx, cy, rho_s, step)
    rho = np.hypot(X - cx, Y - cy)
    own = ~_excluded(X, Y, k, centres, radii, boxes)
    Vs = V * scale - bg
    ring_w = max(1.0, float(step))
    rb = np.floor(rho / ring_w).astype(np.int64)
    ok = own & (V * scale < clip)
    nb = int(rb.max()) + 1
    cnt = np.bincount(rb[ok], minlength=nb)
    sm = np.bincount(rb[ok], weights=Vs[ok], minlength=nb)
    sq = np.bincount(rb[ok], weights=Vs[ok] ** 2, minlength=nb)
    mean = sm / np.maximum(cnt, 1)
    se = np.sqrt(np.maximum(sq / np.maximum(cnt, 1) - mean**2, q * q) / np.maximum(cnt, 1))
    rho_max = R + d
    misses = 0
    for b in range(int((R + d) // ring_w), nb):
        if cnt[b] >= 8 and mean[b] > 3.0 * se[b]:
            rho_max, misses = (b + 1) * ring_w, 0
        else:
            misses += 1
            if misses >= 2:
                break
    if rho_max <= R + d:
        return None
    # the local background just outside the extent (neighbours' glare, ambient light, a black
    # level off the frame median by a fraction of a code value): a constant offset there would
    # reach m(y) as offset / H, largest on the outermost lines
    b_out = int(rho_max // ring_w)
    outside = slice(b_out, b_out + 3)
    off = float(sm[outside].sum() / max(cnt[outside].sum(), 1)) if cnt[outside].sum() >= 8 else 0.0
    # 3. separable fit over the extent: every line, every cs-th column
    cs = max(1, int((2 * rho_max) // 160))
    V, X, Y = _window(gray, cx, cy, rho_max, cs)
    rho = np.hypot(X - cx, Y - cy)
    ok = (rho <= rho_max) & ~_excluded(X, Y, k, centres, radii, boxes) & (V * scale < clip)
    v = (V * scale - bg - off)[ok]
    r_i = np.minimum(np.floor(rho[ok]).astype(np.int64), int(rho_max))
    ylines = Y[ok].astype(np.int64)
    y0 = int(ylines.min())
    yi = ylines - y0
    n_lines = int(yi.max()) + 1
    n_r = int(rho_max) + 1
    inner = np.arange(n_r) < R - 1.0  # on the disc: H = amp (m = 1 is fully on)
    cr = np.bincount(r_i, minlength=n_r)
    H = np.where(inner, amp, np.bincount(r_i, weights=v, minlength=n_r) / np.maximum(cr, 1) / max(m_bar, 1e-3))
    for _ in range(N_ALS):
        h = H[r_i]
        m = np.bincount(yi, weights=h * v, minlength=n_lines) / np.maximum(
            np.bincount(yi, weights=h * h, minlength=n_lines), 1e-300
        )
        mp = m[yi]
        numh = np.bincount(r_i, weights=mp * v, minlength=n_r)
        denh = np.bincount(r_i, weights=mp * mp, minlength=n_r)
        H = np.where(inner | (denh <= 0), H, numh / np.maximum(denh, 1e-300))
    # line weights: 1 / (variance of m(y)): its measurement noise, (pixel variance a + b H + c H^2
    # from the separable model's residuals: read/quantisation, shot noise, non-separability) /
    # sum h^2, plus the waveform's own misfit to one sinusoid (a square wave's harmonics, clipping):
    # the same for every line in units of m, so bright core lines do not outweigh the halo by
    # their photon count when the sinusoid model, not the noise, limits them
    h = H[r_i]
    env = np.maximum(h, 0.0)
    A = np.stack([np.ones_like(v), env, env * env], axis=1)
    coef = np.linalg.lstsq(A, (v - h * m[yi]) ** 2, rcond=None)[0]
    var = np.maximum(A @ np.maximum(coef, 0.0), q * q)
    s_hh = np.bincount(yi, weights=h * h / var, minlength=n_lines)
    lit = s_hh > 0
    noise = np.where(lit, 1.0 / np.maximum(s_hh, 1e-300), np.inf)
    wline = np.where(lit, 1.0 / (noise + _misfit(np.arange(n_lines), m, lit, noise, nu)), 0.0)
    rows = np.flatnonzero(lit) + y0
    return {
        "rows": rows.astype(np.float64),
        "profile": m[lit],
        "weight": wline[lit],
        "rho_max": float(rho_max),
        "lines": (int(rows[0]), int(rows[-1]), int(rows.size)),
    }

"""Covariance (px^2) of each LED's image centre, from its outline fit.

The centre is the centre of the circle (or ellipse) fitted to the edge points of the LED's lines:
on every lit line the left and right crossing of ``frac`` x the line's own level (``frac`` = 0.5,
or 0.2 for the rim refit), :mod:`occjax.decode.measure`. Its error is written as a linear function
of the edge points' errors along the outline normal, eps_i: e = sum_i a_i eps_i, where the a_i are
the fit's influence vectors (first order: the weighted least-squares fit of the outline, for the
algebraic circle fit to within O(sigma^2 / r); A = J^T W J, a_i = -A^-1 J_i w_i, J = d(distance) /
d(cx, cy, shape)). The covariance has four parts, each for a physically different part of eps:

1. **Noise** (pixel noise, JPEG, quantisation that varies from pixel to pixel): the sandwich
   A^-1 (sum_l G_l G_l^T) A^-1 over *lines* (G_l: the score of the line's two edge points, so
   the left/right pair is one cluster: a change of the chord width moves both edges, a change of
   its centre only the line's mean), from the residuals after parts 2 and 3 are removed, times
   n_l / (n_l - p) for the p fitted parameters.
2. **Band phase** (systematic, along the readout axis). The row at line y mixes the light of
   nearby lines through the optical blur (vertical second moment sigma_v^2). With a chord of
   half-width w(y') and band level L(y'), the crossing of line y sits at the L-weighted mean chord:
   delta(y) = sum g L (w(y') - w(y)) / sum g L = w'(y) sigma_v^2 d ln(g*L)/dy + O(sigma_v^4) for a
   Gaussian g; along the outline normal that is -n_y sigma_v^2 s(y), s = d ln(level)/dy: locally
   a shift of the outline along the readout axis by sigma_v^2 s(y). The bands make s periodic, so
   the residuals of neighbouring lines are correlated and a plain s^2 (J^T J)^-1 is wrong in both
   directions: the pattern's periodic part is visible in the residuals but mostly cancels in the
   centre (large LEDs), while its mean over the disc is a translation the residuals cannot show
   (small LEDs: the centre error). So the pattern q_i = -n_y,i s(y_i) is fitted as one more
   regressor (its amplitude kappa ~ sigma_v^2, measured: ~1.3 sigma^2 for a Gaussian blur sigma,
   the tone curve and pixel integration included), and the bias it puts into the plain fit,
   b_band = kappa * sum_i a_i q_i, enters the covariance as b b^T (minus its own noise variance).
3. **Local level** (systematic, both axes). The crossing is at ``frac`` x the line's *maximum*;
   where the disc next to an edge is dimmer than that maximum (vignetting, the cos^4 falloff, an
   emission profile, a hot spot), the crossing lies inside the rim by frac (level - local) / slope
   (local: the mean of 3 pixels ~2.5 sigma_e inside the edge; slope: the two samples around the
   crossing). A brightness gradient across the disc thus shifts the centre towards the bright
   side by ~ g sigma_e r, which the residuals cannot show (it is a translation plus a radius
   change). Its effect b_grad = sum_i a_i eps_i enters like b_band.
4. **Pixel-scale floor** (what the fit cannot see). Deterministic sub-pixel errors of each edge
   point: linear interpolation of the sampled edge (0.011 / sigma_e^2 px rms for a Gaussian edge
   of sigma_e px, sigma_e including the pixel aperture), quantisation (LSB / sqrt(12) / slope)
   and a sampling term E0 = 0.01 px (pixel response, demosaicing; the renderers' 4x4 supersampled
   disc boundary). They depend on the edge's sub-pixel phase, which stays the same over the
   ~2 sqrt(r) lines around each extreme of the outline; treated as coherent over such blocks:
   F = E_pt^2 n_z sum_i a_i a_i^T, n_z = 2 sqrt(r).

Validation: scripts/centre_covariance.py, docs/decoder.md ("Centre covariance").
"""

from __future__ import annotations

import functools
from statistics import NormalDist

import numpy as np

E0_PX = 0.01  # sampling term of the pixel-scale floor (px rms per edge point), part 4
INTERP_PX = 0.011  # linear-interpolation error of a Gaussian edge: INTERP_PX / sigma_e^2 px rms
LOCAL_OFFSET = 2.5  # the local level is read this many sigma_e inside each edge


@functools.lru_cache(maxsize=64)
def _pdf_at_quantile(frac: float) -> float:
    """Standard normal density at the frac quantile: a Gaussian edge of height L and blur sigma
    has slope L * this / sigma where it crosses frac * L."""
    d = NormalDist()
    return d.pdf(d.inv_cdf(frac))


def _outline_params(outlines):
    """(K, 5) cx, cy, a, b, angle (a unit circle where None), (K,) ellipse, (K,) usable."""
    unit = (0.0, 0.0, 1.0, 1.0, 0.0)
    P = np.array([unit if o is None else (o.cx, o.cy, o.a, o.b, o.angle_rad) for o in outlines], np.float64)
    ell = np.array([o is not None and o.kind == "ellipse" for o in outlines])
    ok = np.array([o is not None for o in outlines]) & np.isfinite(P).all(1)
    return P, ell, ok


def outline_geometry(X, Y, P):
    """Points (K, M) against outlines P (K, 5) [cx, cy, a, b, angle]: signed distance (first order,
    (rho - 1) / |grad rho|, outward positive), outward unit normal (nx, ny), and the derivatives of
    the distance by a, b and the angle; each (K, M)."""
    cx, cy, a, b, th = (P[:, i : i + 1] for i in range(5))
    c, s = np.cos(th), np.sin(th)
    dx, dy = X - cx, Y - cy
    u, v = c * dx + s * dy, c * dy - s * dx
    rho = np.maximum(np.sqrt((u / a) ** 2 + (v / b) ** 2), 1e-9)
    gu, gv = u / (a * a * rho), v / (b * b * rho)  # grad rho in (u, v)
    g = np.maximum(np.hypot(gu, gv), 1e-12)
    nx, ny = (c * gu - s * gv) / g, (s * gu + c * gv) / g
    da = -(u * u) / (a**3 * rho * g)
    db = -(v * v) / (b**3 * rho * g)
    dth = u * v * (1 / (a * a) - 1 / (b * b)) / (rho * g)
    return (rho - 1.0) / g, nx, ny, da, db, dth


def _masked_median(A, valid):
    """Median of A over valid entries per row: (K, M) -> (K,) (inf-padded sort)."""
    S = np.sort(np.where(valid, A, np.inf), axis=1)
    n = valid.sum(1)
    return np.where(n > 0, S[np.arange(len(A)), np.clip((n - 1) // 2, 0, A.shape[1] - 1)], np.inf)


def centre_covariance(V, bg, Fe, Wt, outlines, level, lsb=0.0, parts=False):
    """(K, 2, 2) covariance (px^2, oriented crop frame: x along lines, y along the readout) of the
    outline centres of K regions; NaN where there is no outline or fewer lines than parameters.

    V: (K, H, W) the regions' stack (gray units, background ``bg`` outside); Fe (K, 2 He, 4) edge
    features [x, y, 1, x^2 + y^2] (x, y: crop column and line), left edges then right, He lines;
    Wt (K, 2 He) their fit weights (0: no point); outlines: K :class:`~occjax.decode.centre.Outline`
    or None; level (K, H) the level of every crop line above bg; lsb: the quantisation step in gray
    units (0: none).
    ``parts``: also return a dict of the parts (diagnostics).
    """
    K, M = Wt.shape
    He = M // 2
    P, ell, ok = _outline_params(outlines)
    X, Y = Fe[..., 0], Fe[..., 1]
    kcol = np.arange(K)[:, None]
    if ell.any():
        d, nx, ny, da, db, dth = outline_geometry(X, Y, P)
        e = ell[:, None]
        Jshape = [np.where(e, da, da + db), np.where(e, db, 0.0), np.where(e, dth, 0.0)]
    else:  # circles only (the common case): the same numbers, fewer operations
        dx, dy = X - P[:, :1], Y - P[:, 1:2]
        rr = np.maximum(np.sqrt(dx * dx + dy * dy), 1e-9)
        d, nx, ny = rr - P[:, 2:3], dx / rr, dy / rr
        Jshape = [np.full_like(d, -1.0)]
    ns = len(Jshape)
    valid = Wt > 0
    # the points the fit kept (the decoder's trimming rule, on the final outline)
    s = np.maximum(1.4826 * _masked_median(np.abs(d), valid), 0.15)[:, None]
    keep = valid & (d > -3 * s) & (d < 4 * s)
    w = np.where(ell[:, None], keep, Wt * keep)  # cv2.fitEllipseDirect is unweighted
    nk = np.maximum(keep.sum(1), 1)
    lv = level.astype(np.float64)
    li = np.minimum(np.maximum(Y.astype(np.int64), 0), lv.shape[1] - 1)
    lvl = lv[kcol, li]  # (K, M) the line's level
    # --- part 3: the two samples around each crossing, and 3 pixels ~2.5 sigma_e inside it
    Hs, Ws = V.shape[1:]
    base = (kcol * Hs + Y.astype(np.int64)) * Ws
    xf = np.floor(X).astype(np.int64)
    i0 = base + np.minimum(np.maximum(xf, 0), Ws - 2)
    v0, v1 = V.reshape(-1)[i0], V.reshape(-1)[i0 + 1]
    dv = (v1 - v0).astype(np.float64)
    slope = np.maximum(np.abs(dv), 1e-12)
    # frac: the crossing is at bg + frac * level, the same on every point of a region
    frac = (((v0 - bg) + dv * (X - xf)) / np.maximum(lvl, 1e-12) * keep).sum(1) / nk
    frac = np.minimum(np.maximum(frac, 0.05), 0.95)
    pdf = np.array([_pdf_at_quantile(f) for f in np.round(frac, 3).tolist()])
    sig_e = np.minimum(np.maximum(pdf * (lvl * keep).sum(1) / np.maximum((slope * keep).sum(1), 1e-12), 0.3), 20.0)
    inward = np.where(np.arange(M) < He, 1, -1)
    off = np.ceil(LOCAL_OFFSET * sig_e).astype(np.int64)[:, None]
    cxi = np.floor(P[:, :1]).astype(np.int64)
    xin = np.where(inward > 0, np.minimum(xf + 1 + off, cxi - 3), np.maximum(xf - off, cxi + 4))
    iin = base + np.minimum(np.maximum(xin, 1), Ws - 2)  # the 3 pixels xin - 1 .. xin + 1
    loc = (V.reshape(-1)[iin - 1] + V.reshape(-1)[iin] + V.reshape(-1)[iin + 1]) * (1 / 3) - bg
    lim = 3 * sig_e[:, None]
    delta = np.minimum(np.maximum(frac[:, None] * (lvl - loc) / slope, -lim), lim) * keep
    eps_g = -delta * np.abs(nx)  # inward along x -> negative normal distance
    # --- part 2: band pattern q = -n_y d ln(level) / d line
    ln = np.log(np.maximum(lv, 0.05 * np.maximum(lv.max(1, keepdims=True), 1e-12)))
    sl = np.zeros_like(ln)
    sl[:, 1:-1] = 0.5 * (ln[:, 2:] - ln[:, :-2])
    q = -ny * sl[kcol, li]
    # --- design (K, M, p): centre, shape (circle: radius; ellipse: a, b, angle), band
    J = np.stack([-nx, -ny, *Jshape, -q], -1)
    p = J.shape[-1]
    Jw = J * w[..., None]
    A = np.matmul(Jw.transpose(0, 2, 1), J)
    if ns > 1:  # circles in a batch with ellipses: their unused shape columns
        A[:, 3, 3] += ~ell
        A[:, 4, 4] += ~ell
    A += 1e-9 * np.eye(p)
    Ap = A.copy()  # the plain fit: no band column
    Ap[:, -1, :-1] = Ap[:, :-1, -1] = 0.0
    Ai, Api = np.linalg.inv(np.stack([A, Ap]))
    dc = d - eps_g
    beta = np.matmul(Ai, np.matmul(Jw.transpose(0, 2, 1), dc[..., None]))  # (K, p, 1)
    res = (dc - np.matmul(J, beta)[..., 0]) * keep
    # influence of each point on the plain fit's centre, a_i = -(Ap^-1 J_i w_i)[:2], and on the
    # band amplitude (the augmented fit's last parameter), one product: (K, M, 3)
    h = -np.matmul(Jw, np.concatenate([Api[:, :2], Ai[:, -1:]], 1).transpose(0, 2, 1))
    a = h[..., :2]
    anx = np.abs(nx)
    # a^T [a, a n_x^2, q, eps_g, d]: the floor's sum a a^T, the local-level noise's, u_band, b_grad
    # and the step to the geometric least-squares optimum of these points (b_fit = -step: the
    # algebraic ellipse fit, cv2.fitEllipseDirect, is biased by up to ~0.2 px on a row-sampled
    # outline; the circle fits sit at the optimum)
    T = np.matmul(
        a.transpose(0, 2, 1),
        np.stack([*a.transpose(2, 0, 1), *(a * (anx * anx)[..., None]).transpose(2, 0, 1), q, eps_g, d * keep], -1),
    )
    aa, aga, u_band, b_grad, b_fit = T[..., :2], T[..., 2:4], T[..., 4], T[..., 5], -T[..., 6]
    # --- part 1: line-clustered sandwich (the two edges of a line are one cluster); the same
    # clusters give the noise of kappa
    nl = (keep[:, :He] | keep[:, He:]).sum(1)
    npar = np.where(ell, 6, 4)
    corr = nl / np.maximum(nl - npar, 1)
    g = h * res[..., None]
    G = g[:, :He] + g[:, He:]
    B = np.matmul(G.transpose(0, 2, 1), G) * corr[:, None, None]  # (K, 3, 3)
    Sn, var_kappa = B[:, :2, :2], B[:, 2, 2]
    # noise of the local-level prediction: its line-to-line scatter (the pattern is smooth)
    dd = delta.reshape(K, 2, He)
    kd = keep.reshape(K, 2, He)
    kd = kd[..., 1:] & kd[..., :-1]
    var_delta = 0.5 * ((dd[..., 1:] - dd[..., :-1]) ** 2 * kd).sum((1, 2)) / np.maximum(kd.sum((1, 2)), 1)
    # kappa: the regression where the band pattern is not a translation of the outline, else the
    # optics (kappa ~ sigma_v^2 ~ sigma_e^2, isotropic blur; relative sd 1 for motion, tone
    # curves): inverse-variance combination, kept >= 0
    k0 = sig_e**2
    v_post = 1.0 / (1.0 / np.maximum(var_kappa, 1e-30) + 1.0 / k0**2)
    kappa = np.maximum(v_post * (-beta[:, -1, 0] / np.maximum(var_kappa, 1e-30) + 1.0 / k0), 0.0)
    b = kappa[:, None] * u_band + b_grad + b_fit
    # squared bias, with the noise of the local-level estimate taken out (scalar shrinkage by its
    # share of the trace, which keeps the matrix positive semidefinite)
    Sb = b[:, :, None] * b[:, None, :] + v_post[:, None, None] * u_band[:, :, None] * u_band[:, None, :]
    tb = Sb[:, 0, 0] + Sb[:, 1, 1]
    Sb *= np.maximum(1.0 - var_delta * (aga[:, 0, 0] + aga[:, 1, 1]) / np.maximum(tb, 1e-300), 0.0)[:, None, None]
    # --- part 4: pixel-scale floor, coherent over n_z = 2 sqrt(r) lines
    e_pt2 = E0_PX**2 + (INTERP_PX / sig_e**2) ** 2 + (lsb * lsb / 12) * ((keep / (slope * slope)).sum(1) / nk)
    Fl = (e_pt2 * 2 * np.sqrt(np.sqrt(P[:, 2] * P[:, 3])))[:, None, None] * aa
    S = Sn + Sb + Fl
    S[~(ok & (nl > npar))] = np.nan
    if parts:
        return S, dict(Sn=Sn, Sb=Sb, F=Fl, b=b, kappa=kappa, sig_e=sig_e, frac=frac, keep=keep)
    return S

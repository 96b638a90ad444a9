"""Covariance (px^2) of each LED's image centre, from its outline fit.

The centre is the centre of the circle (or ellipse) fitted to the edge points of the LED's lines:
on every lit line the left and right crossing of ``frac`` x the line's own level (``frac`` = 0.5,
or 0.2 for the rim refit), :mod:`occjax.decode.measure`. Its error is written as a linear function
of the edge points' errors along the outline normal, eps_i: e = sum_i a_i eps_i, where the a_i are
the fit's influence vectors (first order: the weighted least-squares fit of the outline, for the
algebraic circle fit to within O(sigma^2 / r); A = J^T W J, a_i = -A^-1 J_i w_i, J = d(distance) /
d(cx, cy, shape)). The covariance has five parts, each for a physically different part of eps:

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
   regressor (its amplitude kappa ~ sigma_v^2, measured 1.0-1.4 sigma^2 for a Gaussian blur
   sigma, the pixel aperture and tone curve included). Where the pattern is nearly a translation
   (an LED shorter than a band period) the regression cannot see kappa: it is combined by inverse
   variance with the optics' kappa_0 = sigma_e^2 (isotropic blur; relative sd 1 for motion blur
   and tone curves). The bias in the plain fit, b_band = kappa u, u = sum_i a_i q_i, enters as
   b b^T + var(kappa) u u^T (the posterior mean square).
3. **Local level** (systematic, both axes). The crossing is at ``frac`` x the line's *maximum*;
   where the disc next to an edge is dimmer than that maximum (vignetting, the cos^4 falloff, an
   emission profile, a hot spot), the crossing lies inside the rim by frac (level - local) / slope
   (local: the mean of 3 pixels ~2.5 sigma_e inside the edge; slope: the two samples around the
   crossing). A brightness gradient across the disc thus shifts the centre towards the bright
   side by ~ g sigma_e r, which the residuals cannot show (it is a translation plus a radius
   change). g, one per region, is bounded by |g| (x_R - x_L) <= 1/2 on the chords it is fitted
   on. Its effect b_grad = sum_i a_i eps_i adds to b; b b^T is shrunk by the share of its
   trace that the noise of the local samples explains (their line-to-line scatter). b also holds
   the step from the decoder's outline to the geometric least-squares optimum of the same points,
   -sum_i a_i d_i: zero for the circle fits, up to ~0.2 px for ``cv2.fitEllipseDirect`` (algebraic)
   on a row-sampled tilted disc.
4. **Pixel-scale floor** (what the fit cannot see). Deterministic sub-pixel errors of each edge
   point: linear interpolation of the sampled edge (0.011 / sigma_e^2 px rms for a Gaussian edge
   of sigma_e px, sigma_e including the pixel aperture), quantisation (LSB / sqrt(12) / slope,
   the slope of the edge model level pdf / sigma_e) and a sampling term E0 = 0.01 px (pixel
   response, demosaicing; the renderers' 4x4 supersampled disc boundary). They depend on the
   edge's sub-pixel phase, which repeats over the lines on which the edge moves less than a
   pixel: n_i = |n_x / n_y| lines around point i (at most n_z = 2 sqrt(r), the extremes of the
   outline). The residual sandwich (part 1) holds each point's share once; the floor adds the
   other n_i - 1 copies: F = E_pt^2 sum_i (n_i - 1) a_i a_i^T (``LOCAL_COHERENCE``, off by
   default: on the simulator it removes most of the over-coverage, on the independent renderer
   ``occjax/testing/stripes.py`` it under-covers; the default is the conservative
   F = E_pt^2 n_z sum_i a_i a_i^T for every point). With it, the readout axis keeps at least the
   n_z floor (``READOUT_FLOOR``): the centre there is fixed by the first and last lines of the
   disc, whose errors depend on the one sub-pixel phase of each end of the disc against the line
   grid, which no residual shows.
5. **Ellipticity of a circle fit** (``ELLIPTICITY_TERM``). A slightly elliptic outline (a tilted
   disc, rolling-shutter shear) that the decoder keeps a circle (its F test wants b / a < 0.97)
   leaves cos 2 phi, sin 2 phi in the residuals: part 1 would count it line by line as noise,
   though it moves the circle centre only through the asymmetry of the sampled lines (dark bands,
   trimmed points). It is fitted as two more regressors h (residuals of part 1 cleaned of it) and
   its bias b_h = sum_i a_i h_i c enters as b_h b_h^T (up to 1 px on a 51 px disc with b / a =
   0.974 whose trimming kept 60 % of its points). That bias is measured, not unknown: against the
   truth the decoded centres' errors follow b_h with correlation 0.99 / 0.95 (x / y; slope 1.18 /
   1.04) on independent-720p, so it can be subtracted from the centre (``ELLIPTICITY_CORRECTION``,
   off by default: see there; the
   covariance then holds the noise of the corrected centre, the harmonic's included: the sandwich
   of its influence [a_i] - u_h (A_h^-1)[c rows], and the first-order b_h's model error
   (``ELLIPTICITY_MODEL_REL`` b_h)^2, measured 0.19-0.28 |b_h| rms) where the harmonic is measured (its
   chi-square(2) beyond ``ELLIPTICITY_TEST_CHI2``) and the band model holds (sigma_e < 0.1 r,
   ``ELLIPTICITY_MAX_BLUR``: on smaller blurred LEDs the band pattern's misfit leaks into the
   harmonic); elsewhere b_h b_h^T stays in the covariance (docs/decoder.md, "Ellipticity
   correction").

Validation: scripts/centre_covariance.py, docs/decoder.md ("Centre covariance").
"""

from __future__ import annotations

import functools
from statistics import NormalDist

import numpy as np

LOCAL_LEVEL_CORRECTION = True  # subtract the local-level bias b_grad from the centre (part 3)
E0_PX = 0.01  # sampling term of the pixel-scale floor (px rms per edge point), part 4
INTERP_PX = 0.011  # linear-interpolation error of a Gaussian edge: INTERP_PX / sigma_e^2 px rms
LOCAL_OFFSET = 2.5  # the local level is read this many sigma_e inside each edge
ELLIPTICITY_TERM = True  # circles: fit the outline's 2nd harmonic (part 5)
# (with ELLIPTICITY_TERM) subtract its bias b_h from the centre; the covariance then holds its noise
# and its model error (else b_h b_h^T, which counts a bias the decoder measures as if it were unknown).
# Off by default: 4-5x better centres on slightly elliptic discs (independent-720p, phone-1080p), and
# their covariance covers them, but (1) the recording model's pixel factor, which comes out below 1
# by ~20 % even on centres drawn exactly from their covariance (scripts/recording_coverage_ab.py
# "exact"), is then applied and the positions under-cover (phone-1080p 0.93 / 0.87 / 0.83); (2) on the
# tilted tone-calibration scene one frame then fails the model check at a 3x focal (an LED 0.7 px off
# that the correction does not touch weighs more against the corrected ones). docs/decoder.md
ELLIPTICITY_CORRECTION = False
# the first-order b_h's relative error (sd), its model error in the corrected centre's covariance:
# the corrected centres' error along b_h is 0.19-0.28 of |b_h| rms (independent-720p 0.28,
# phone-1080p 0.19, the tilted scene 0.25, their noise included), the same sign over an LED's frames
# (a systematic of the sampling, not noise); the band column's leakage into the harmonic explains
# 0.003-0.006 px of it (c refitted without it), the ellipse's higher harmonics (c^2 / r) < 0.01 px
ELLIPTICITY_MODEL_REL = 0.25
ELLIPTICITY_TEST_CHI2 = 13.8155  # ... where the harmonic's chi-square(2) exceeds its 1 - 1e-3 quantile
# ... and the band-phase model holds (edge width sigma_e below this share of the radius, the first-order
# band term's limit, docs/decoder.md "Limits"): beyond it the band pattern's misfit leaks into the harmonic
ELLIPTICITY_MAX_BLUR = 0.1
# floor coherent only over the lines where the edge stays in one pixel column (off: it leaves the
# independent renderer's LEDs under-covered, docs/decoder.md "Covariance after the bias fix")
LOCAL_COHERENCE = False
READOUT_FLOOR = True  # (with LOCAL_COHERENCE) along the readout axis at least the n_z floor
_PAIR = np.arange(2)[:, None, None]  # the two samples around a crossing
_TRIPLE = np.arange(-1, 2)[:, None, None]  # three pixels centred on a sample position


@functools.lru_cache(maxsize=64)
def _pdf_at_quantile(frac: float) -> float:
    """Standard normal density at the frac quantile: a Gaussian edge of height L and blur sigma
    has slope L * this / sigma where it crosses frac * L."""
    d = NormalDist()
    return d.pdf(d.inv_cdf(frac))


def _outline_params(outlines):
    """(K, 5) cx, cy, a, b, angle (a unit circle where None), (K,) residual rms px, (K,) ellipse,
    (K,) usable."""
    unit = (0.0, 0.0, 1.0, 1.0, 0.0, 1.0)
    Q = np.array([unit if o is None else (o.cx, o.cy, o.a, o.b, o.angle_rad, o.rms_px) for o in outlines], np.float64)
    ell = np.array([o is not None and o.kind == "ellipse" for o in outlines])
    ok = np.array([o is not None for o in outlines]) & np.isfinite(Q).all(1)
    return Q[:, :5], Q[:, 5], ell, ok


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


def centre_covariance(
    V,
    bg,
    Fe,
    Wt,
    outlines,
    level,
    lsb=0.0,
    parts=False,
    correct=None,
    *,
    stack_width=None,
    stack_height=None,
    general=False,
):
    """(K, 2, 2) covariance (px^2, oriented crop frame: x along lines, y along the readout) of the
    outline centres of K regions; NaN where there is no outline or fewer lines than parameters;
    and the (K, 2) shift (px) to add to those centres: -b_grad, the local-level bias of part 3,
    when ``correct`` (default :data:`LOCAL_LEVEL_CORRECTION`), else zeros. With the correction the
    covariance is that of the corrected centre: b_grad leaves the bias term, and the noise of the
    local samples is already in part 1 (its residuals are those of the corrected edge points). NumPy:
    a compiled version measured no faster, also over 16 frames' regions (docs/performance.md,
    rounds 6 and 7).

    V: (K, H, W) the regions' stack (gray units, background ``bg`` outside: one level, or (K,)
    each region's); Fe (K, 2 He, 4) edge
    features [x, y, 1, x^2 + y^2] (x, y: crop column and line), left edges then right, He lines;
    Wt (K, 2 He) their fit weights (0: no point); outlines: K :class:`~occjax.decode.centre.Outline`
    or None; level (K, H) the level of every crop line above bg; lsb: the quantisation step in gray
    units (0: none). ``parts``: also return a dict of the parts (diagnostics). stack_width,
    stack_height: (K,) the width and height of the stack of each region's own frame (when V
    stacks several frames' regions; default V's): its local-level samples stay within that
    width, and the level's slope is 0 on that stack's last line as on V's. general: the
    ellipses' design (first-order distance, the a, b, angle columns) for circles too, as when
    their own frame's stack holds an ellipse.

    Every sum over points is one product of per-point feature stacks: the fit's normal matrix
    A = sum w J J^T, the floor's sum w^2 J J^T, the local-level noise's sum w^2 n_x^2 J J^T and
    sum w J [d, q, eps] (K, p, 3); the influences a_i = -(A^-1 J_i w_i)[:2] never appear per point.
    """
    K, M = Wt.shape
    He = M // 2
    bg = np.broadcast_to(np.asarray(bg, np.float64), (K,))  # (K,): each region's frame background
    P, rms, ell, ok = _outline_params(outlines)
    X = Fe[..., 0]
    yi = Fe[..., 1].astype(np.int64)
    if ell.any() or general:
        d, nx, ny, da, db, dth = outline_geometry(X, Fe[..., 1], P)
        e = ell[:, None]
        shape = [np.where(e, da, da + db), np.where(e, db, 0.0), np.where(e, dth, 0.0)]
    else:  # circles only (the common case): the same numbers, fewer operations
        dxy = Fe[..., :2] - P[:, None, :2]
        rr = np.sqrt((dxy * dxy).sum(-1)) + 1e-12
        d = rr - P[:, 2:3]
        nxy = dxy / rr[..., None]
        nx, ny = nxy[..., 0], nxy[..., 1]
        shape = [np.full_like(d, -1.0)]
    # the points the fit kept: the decoder's trimming rule (-3 s, 4 s) with s its residual rms
    s = np.maximum(rms, 0.15)[:, None]
    keep = (Wt > 0) & (d > -3 * s) & (d < 4 * s)
    w = np.where(ell[:, None], keep, Wt * keep)  # cv2.fitEllipseDirect is unweighted
    rows = np.arange(K)[:, None]
    lvl = level[rows, yi].astype(np.float64)  # (K, M) the point's line level
    # --- part 3: the two samples around each crossing give the crossing's fraction of the line
    # level (0.5, or 0.2 for the rim refit; one value per region) and the edge width sigma_e =
    # level pdf(quantile of frac) / slope; then the mean of 3 pixels ~2.5 sigma_e inside
    Ws = V.shape[2]
    Vf = V.reshape(-1)
    base = yi * Ws + (np.arange(K) * (V.shape[1] * Ws))[:, None]
    xf = X.astype(np.int64)  # x >= 0: floor
    v0, v1 = Vf[(base + np.minimum(xf, Ws - 2))[None] + _PAIR].astype(np.float64)  # (float64 arithmetic)
    slope = np.abs(v1 - v0) + 1e-12
    j = np.argmax(keep, axis=1)  # one kept point per region
    k1 = rows[:, 0]
    fr = (v0[k1, j] - bg + (v1[k1, j] - v0[k1, j]) * (X[k1, j] - xf[k1, j])) / (lvl[k1, j] + 1e-12)
    frac = np.minimum(np.maximum(fr, 0.05), 0.95)
    pdf = np.array([_pdf_at_quantile(f) for f in np.round(frac, 3).tolist()])
    sig_e = np.minimum(np.maximum(pdf * (lvl * keep).sum(1) / ((slope * keep).sum(1) + 1e-12), 0.3), 20.0)
    off = np.ceil(LOCAL_OFFSET * sig_e).astype(np.int64)[:, None]
    cxi = P[:, :1].astype(np.int64)
    xin = np.empty_like(xf)
    np.minimum(xf[:, :He] + (1 + off), cxi - 3, out=xin[:, :He])
    np.maximum(xf[:, He:] - off, cxi + 4, out=xin[:, He:])
    xin = np.minimum(np.maximum(xin, 1), (Ws if stack_width is None else np.asarray(stack_width)[:, None]) - 2)
    loc = Vf[(base + xin)[None] + _TRIPLE].astype(np.float64).mean(0) - bg[:, None]
    lim = 3 * sig_e[:, None]
    delta = np.minimum(np.maximum((frac[:, None] * (lvl - loc)) / slope, -lim), lim) * keep
    anx = np.abs(nx)
    eps_g = -delta * anx  # inward along x -> negative normal distance
    # the correction (LOCAL_LEVEL_CORRECTION): the part of the local levels that moves the centre
    # is their left-right difference on every line, (loc_R - loc_L) / level = g (x_R - x_L) for
    # a brightness gradient g along the lines (cos^4, emission angle, vignetting). One g per
    # region by least squares over its lines (the per-edge levels and slopes are too noisy on
    # domed and hot-spot discs); the crossings then sit c g (x_R - x_L) / 2 inside (dim side) and
    # outside (bright side) their rim, c = frac sigma_e / pdf (the edge's width at the crossing)
    sep = (xin[:, He:] - xin[:, :He]).astype(np.float64)
    both = keep[:, :He] & keep[:, He:] & (sep >= 4)
    rel = (loc[:, He:] - loc[:, :He]) / (lvl[:, :He] + 1e-12)
    ss = (both * sep * sep).sum(1) + 1e-12
    g_rel = (both * rel * sep).sum(1) / ss
    n_b = both.sum(1)
    var_g = (both * (rel - g_rel[:, None] * sep) ** 2).sum(1) / np.maximum(n_b - 1, 1) / ss
    # the model's bound: |g| (x_R - x_L) <= 1/2 on the chords g is fitted on (the level changing by at
    # most half of it across the disc); lines without edge points (dark bands, a batched stack's
    # padding) are no chords: their sep is the crop's, not the disc's
    gmax = 0.5 / (np.where(both, sep, 0.0).max(1) + 1)
    g_rel = np.minimum(np.maximum(g_rel, -gmax), gmax)
    chord = np.concatenate([X[:, He:] - X[:, :He]] * 2, 1)
    side = np.concatenate([np.full(He, 1.0), np.full(He, -1.0)])  # left edges: inside when g > 0
    pat = (frac * sig_e / pdf)[:, None] * 0.5 * chord * side * anx * keep  # d(inward shift) / d g
    # --- part 2: band pattern    # --- part 2: band pattern q = -n_y d ln(level) / d line
    level = level.astype(np.float64)
    ln = np.log(np.maximum(level, 0.05 * level.max(1, keepdims=True) + 1e-12))
    sl = np.zeros(ln.shape)
    sl[:, 1:-1] = 0.5 * (ln[:, 2:] - ln[:, :-2])
    if stack_height is not None:
        sl[np.arange(ln.shape[1]) >= np.asarray(stack_height)[:, None] - 1] = 0.0
    q = -ny * sl[rows, yi]
    # --- design (K, M, p): centre, shape (circle: radius; ellipse: a, b, angle), band; with
    # ELLIPTICITY_TERM two more columns (part 5) in the same array: J, Z are views of Jh, Zh
    p = 3 + len(shape)
    nh = 2 if ELLIPTICITY_TERM else 0
    Jh = np.empty((K, M, p + nh))
    np.negative(nx, out=Jh[..., 0])
    np.negative(ny, out=Jh[..., 1])
    for i, col in enumerate(shape):
        Jh[..., 2 + i] = col
    np.negative(q, out=Jh[..., p - 1])
    if nh:
        circ = (~ell)[:, None]
        Jh[..., p] = np.where(circ, nx * nx - ny * ny, 0.0)
        Jh[..., p + 1] = np.where(circ, 2 * nx * ny, 0.0)
    Zh = Jh * w[..., None]
    J, Z = Jh[..., :p], Zh[..., :p]
    correct = LOCAL_LEVEL_CORRECTION if correct is None else correct
    if correct:
        eps_g = -g_rel[:, None] * pat
    dqe = np.stack([d * keep, q, eps_g, pat], -1)
    # every sum over points in one product: sum w J^h [J^h, w J, d, q, eps_g, pat, n_x^2 ...]
    sums = np.matmul(Zh.transpose(0, 2, 1), np.concatenate([Jh, Z, dqe], -1))  # (K, p + nh, 2 p + nh + 4)
    Ah = sums[:, :, : p + nh] + 1e-9 * np.eye(p + nh)
    A = Ah[:, :p, :p].copy()
    M2, v = sums[:, :p, p + nh : 2 * p + nh], sums[:, :p, 2 * p + nh :]
    if p > 4:  # circles in a batch with ellipses: their unused shape columns
        A[:, 3, 3] += ~ell
        A[:, 4, 4] += ~ell
        Ah[:, 3, 3] += ~ell
        Ah[:, 4, 4] += ~ell
    Ap = A.copy()  # the plain fit: no band column
    Ap[:, -1, :-1] = Ap[:, :-1, -1] = 0.0
    if nh:
        Ah[:, p:, p:] += ell[:, None, None] * np.eye(2)
        # the three inverses in one call: A and Ap padded to Ah's size by an identity block
        pad = np.zeros((2, K, p + nh, p + nh))
        pad[0, :, :p, :p], pad[1, :, :p, :p] = A, Ap
        pad[:, :, p:, p:] = np.eye(nh)
        Ai, Api, Ahi = np.linalg.inv(np.concatenate([pad, Ah[None]]))
        Ai, Api = Ai[:, :p, :p], Api[:, :p, :p]
    else:
        Ai, Api = np.linalg.inv(np.stack([A, Ap]))
    Zn = Z * anx[..., None]
    M3 = np.matmul(Zn.transpose(0, 2, 1), Zn)  # sum w^2 n_x^2 J J^T
    vdc = v[..., 0] - v[..., 2]  # sum w J (d - eps_g)
    beta = np.matmul(Ai, vdc[..., None])  # the augmented fit of the corrected residuals
    if nh:
        # circles: a slightly elliptic outline (tilt, rolling-shutter shear; the decoder's F test
        # keeps it a circle below b / a = 0.97) leaves cos 2 phi, sin 2 phi in the residuals. It
        # is not noise (the sandwich would count it line by line) but a bias of the circle centre
        # through the actual sampling (zero for a centrally symmetric set of lines): fitted as
        # two more regressors, its residuals cleaned and its bias b_h = sum_i a_i h_i c kept.
        # sum w J^h (d - eps_g) keep: from the product's d and eps_g columns (eps_g is 0 off keep)
        rh = sums[:, :, 2 * p + nh] - sums[:, :, 2 * p + nh + 2]
        bh = np.matmul(Ahi, rh[..., None])
        res = (d - eps_g - np.matmul(Jh, bh)[..., 0]) * keep
        u_h = -np.matmul(Api, sums[:, :p, p : p + nh])[:, :2]  # (K, 2, 2): sum_i a_i h_i
        b_h = np.matmul(u_h, bh[:, p:])[..., 0]
    else:
        res = (d - eps_g - np.matmul(J, beta)[..., 0]) * keep
        b_h = np.zeros((K, 2))
    # --- part 1: line-clustered sandwich (the two edges of a line are one cluster); the same
    # clusters give the noise of kappa
    g = Zh * res[..., None]
    G = g[:, :He] + g[:, He:]
    Bsh = np.matmul(G.transpose(0, 2, 1), G)  # (K, p + nh, p + nh)
    Bs = Bsh[:, :p, :p]
    nl = (keep[:, :He] | keep[:, He:]).sum(1)
    npar = np.where(ell, 6, 4)
    corr = nl / np.maximum(nl - npar - (2 * ~ell if ELLIPTICITY_TERM else 0), 1)
    L2 = np.concatenate([Api[:, :2], Ai[:, -1:]], 1)  # rows: the plain fit's centre, kappa
    Bq = np.matmul(np.matmul(L2, Bs), L2.transpose(0, 2, 1)) * corr[:, None, None]
    Sn, var_kappa = Bq[:, :2, :2], Bq[:, 2, 2] + 1e-30
    ell_corr = bool(nh) and ELLIPTICITY_CORRECTION
    if ell_corr:
        # the corrected centre, plain centre - u_h c: its influence on the scores sum w J^h eps is
        # [Pc, 0] - u_h (Ah^-1)[p:], so its noise (the harmonic's included) is that sandwich.
        # Only where the harmonic is measured (its chi-square(2) beyond ELLIPTICITY_TEST_CHI2):
        # a round disc's c is noise, and subtracting u_h c adds it to the centre (small LEDs,
        # whose few lines leave u_h large, lost 1.5-2x in their centres' rms); there b_h b_h^T
        # stays in the covariance as before
        Hc = Ahi[:, p:]
        Sc = np.matmul(np.matmul(Hc, Bsh), Hc.transpose(0, 2, 1)) * corr[:, None, None] + 1e-30 * np.eye(nh)
        c = bh[:, p:, 0]
        d2c = np.einsum("ki,kij,kj->k", c, np.linalg.inv(Sc), c)
        apply_h = (~ell) & (d2c > ELLIPTICITY_TEST_CHI2) & (sig_e < ELLIPTICITY_MAX_BLUR * P[:, 2])
        Lc = np.concatenate([Api[:, :2], np.zeros((K, 2, nh))], -1) - np.matmul(u_h, Hc)
        Snc = np.matmul(np.matmul(Lc, Bsh), Lc.transpose(0, 2, 1)) * corr[:, None, None]
        # the first-order correction's own model error (ELLIPTICITY_MODEL_REL of b_h, along b_h)
        bm = ELLIPTICITY_MODEL_REL * b_h
        Snc = Snc + bm[:, :, None] * bm[:, None, :]
        Sn = np.where(apply_h[:, None, None], Snc, Sn)
    else:
        apply_h = np.zeros(K, bool)
    Pc = Api[:, :2]
    Pct = Pc.transpose(0, 2, 1)
    aa = np.matmul(np.matmul(Pc, M2), Pct)  # sum a a^T
    tr_aga = np.einsum("kij,kjl,kil->k", Pc, M3, Pc)  # trace sum a a^T n_x^2
    uv = -np.matmul(Pc, v)  # (K, 2, 4): -sum a d (the step), u_band, b_grad, -d b_grad / d g
    u_band, b_grad, b_fit, u_g = uv[..., 1], uv[..., 2], -uv[..., 0], uv[..., 3]
    # noise of the local-level prediction: its line-to-line scatter (the pattern is smooth)
    dd = delta.reshape(2 * K, He)
    kd = keep.reshape(2 * K, He)
    kd = kd[:, 1:] & kd[:, :-1]
    ddd = (dd[:, 1:] - dd[:, :-1]) * kd
    var_delta = 0.5 * (ddd * ddd).reshape(K, -1).sum(1) / np.maximum(kd.reshape(K, -1).sum(1), 1)
    # kappa: the regression where the band pattern is not a translation of the outline, else the
    # optics (kappa ~ sigma_v^2 ~ sigma_e^2, isotropic blur; relative sd 1 for motion, tone
    # curves): inverse-variance combination, kept >= 0
    k0 = sig_e * sig_e
    v_post = 1.0 / (1.0 / var_kappa + 1.0 / (k0 * k0))
    kappa = np.maximum(v_post * (-beta[:, -1, 0] / var_kappa + 1.0 / k0), 0.0)
    usable = ok & (nl > npar) & np.isfinite(b_grad).all(1)
    shift = np.where(usable[:, None], -b_grad, 0.0) if correct else np.zeros((K, 2))
    shift = shift + np.where((usable & apply_h)[:, None], -b_h, 0.0)
    b = kappa[:, None] * u_band + b_fit + (0.0 if correct else b_grad)
    Sb = b[:, :, None] * b[:, None, :] + v_post[:, None, None] * u_band[:, :, None] * u_band[:, None, :]
    bh_left = np.where(apply_h[:, None], 0.0, b_h)  # (not added to b: no cancellation against the band bias)
    Sb += bh_left[:, :, None] * bh_left[:, None, :]
    if correct:  # the noise of the estimated gradient
        Sb += var_g[:, None, None] * u_g[:, :, None] * u_g[:, None, :]
    else:
        # squared bias, with the noise of the local-level estimate taken out (scalar shrinkage by
        # its share of the trace, which keeps the matrix positive semidefinite)
        Sb *= np.maximum(1.0 - var_delta * tr_aga / (Sb[:, 0, 0] + Sb[:, 1, 1] + 1e-300), 0.0)[:, None, None]
    # --- part 4: pixel-scale floor
    e_pt2 = E0_PX**2 + (INTERP_PX / (sig_e * sig_e)) ** 2
    if lsb:  # quantisation over the edge's model slope (level pdf / sigma_e; a sampled slope can be 0)
        slope_m = lvl * (pdf / sig_e)[:, None] + 1e-12
        e_pt2 = e_pt2 + (lsb * lsb / 12) * (keep / (slope_m * slope_m)).sum(1) / np.maximum(keep.sum(1), 1)
    n_z = 2 * np.sqrt(np.sqrt(P[:, 2] * P[:, 3]))
    F = (e_pt2 * n_z)[:, None, None] * aa  # coherent over n_z lines
    if LOCAL_COHERENCE:
        # the sub-pixel phase of an edge point repeats over the lines on which the edge moves less
        # than a pixel: |n_x / n_y| lines (<= n_z near the extremes of the outline); the residual
        # sandwich already holds each point once, the floor adds the other n_i - 1 copies
        n_i = np.minimum(anx / np.maximum(np.abs(ny), 1e-6), n_z[:, None])
        Zc = Z * np.sqrt(np.maximum(n_i - 1.0, 0.0))[..., None]
        Fl = e_pt2[:, None, None] * np.matmul(np.matmul(Pc, np.matmul(Zc.transpose(0, 2, 1), Zc)), Pct)
        if READOUT_FLOOR:
            Fl[:, 1, 1] += np.maximum(F[:, 1, 1] - Fl[:, 1, 1], 0.0)
        F = Fl
    S = Sn + Sb + F
    S[~(ok & (nl > npar))] = np.nan
    if parts:
        return (
            S,
            shift,
            dict(
                Sn=Sn,
                Sb=Sb,
                F=S - Sn - Sb,
                b=b,
                b_fit=b_fit,
                b_grad=b_grad,
                b_h=b_h,
                kappa=kappa,
                sig_e=sig_e,
                frac=frac,
                keep=keep,
                Sb_band=v_post[:, None, None] * u_band[:, :, None] * u_band[:, None, :],
            ),
        )
    return S, shift

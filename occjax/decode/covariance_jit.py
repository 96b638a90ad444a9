"""The centre covariance (:func:`occjax.decode.covariance.centre_covariance`) as one compiled program.

The NumPy implementation (``covariance._centre_covariance_np``, the reference) makes ~150 NumPy
calls on (K, M) ~ (6, 116) arrays per frame, about 1 ms of per-call overhead; this module runs the
same arithmetic as one XLA program (:func:`occjax.compiled.exported_jit`: traced once, stored on
disk, so a later process only compiles or loads it). Off by default (``OCCJAX_DECODE_JIT=1``,
:data:`occjax.decode.covariance.COMPILED`): on 2 shared cores the program's ~0.3 ms of XLA:CPU
kernels plus dispatch and thread hand-off cost as much process CPU as the NumPy calls
(docs/performance.md, round 6); it is the starting point for a kernel over several frames.

Shapes are padded to buckets so that a recording needs one or two programs: regions K -> a power
of two >= 4, edge lines per side He -> a power of two >= 16 (each side padded on its own, padded
points have weight 0), crop lines H -> a power of two >= 16, and the crop stack ``V`` is passed
flat (K H W values padded to a power of two >= 4096) with its real H and W as run-time scalars, so
the crop width needs no bucket. Padded regions are sliced off; padded lines and points enter no sum
(weight 0, masked out of the maxima).

Equal to the reference within float64 rounding (``tests/test_decode_covariance_jit.py``: random
regions, real frames), except that both read the float32 pixel samples into float64 before any
arithmetic.
"""

from __future__ import annotations

import math

import numpy as np

_PROGRAM = None  # the exported_jit program, made on first use (imports jax)


def _bucket(n: int, smallest: int) -> int:
    b = smallest
    while b < n:
        b *= 2
    return b


def _inv_spd(A):
    """Inverse of a batch of small symmetric positive definite matrices (K, n, n): Gauss-Jordan
    elimination without pivoting (stable for SPD matrices), unrolled over the n pivots, one fused
    step each (XLA:CPU runs ``jnp.linalg.inv`` as LAPACK calls and a pivot loop, ~35 us each)."""
    import jax.numpy as jnp

    n = A.shape[-1]
    M = jnp.concatenate([A, jnp.broadcast_to(jnp.eye(n), A.shape)], -1)
    idx = jnp.arange(n)[None, :, None]
    for i in range(n):
        row = M[:, i : i + 1] / M[:, i : i + 1, i : i + 1]
        M = jnp.where(idx == i, row, M - M[:, :, i : i + 1] * row)
    return M[:, :, n:]


def _drop_last(Bi, k):
    """Inverse of the leading block of a matrix whose inverse is Bi (K, n, n), without its last
    k rows and columns (Schur complement: B11^-1 = Bi11 - Bi12 Bi22^-1 Bi21; k = 1 or 2, closed form)."""
    import jax.numpy as jnp

    m = Bi.shape[-1] - k
    B11, B12, B21, B22 = Bi[:, :m, :m], Bi[:, :m, m:], Bi[:, m:, :m], Bi[:, m:, m:]
    if k == 1:
        return B11 - B12 * B21 / B22
    a, b, c, d = B22[:, 0, 0], B22[:, 0, 1], B22[:, 1, 0], B22[:, 1, 1]
    det = a * d - b * c
    inv22 = jnp.stack([jnp.stack([d, -b], -1), jnp.stack([-c, a], -1)], -2) / det[:, None, None]
    return B11 - jnp.matmul(jnp.matmul(B12, inv22), B21)


def _kernel(Vf, pts, reg, level, scal, *, mixed, quantised, correct, flags):
    """One frame's K regions (padded): returns S (K, 2, 2) and shift (K, 2); see the module."""
    import jax
    import jax.numpy as jnp

    (
        elliptic_term,
        elliptic_correction,
        elliptic_chi2,
        elliptic_max_blur,
        local_coherence,
        readout_floor,
        e0_px,
        interp_px,
        local_offset,
    ) = flags
    X, Y, Wt = pts  # (K, M) each
    P, rms, ell, ok = reg[:, :5], reg[:, 5], reg[:, 6] > 0, reg[:, 7] > 0
    Hr, Ws, He_r = (scal[i].astype(jnp.int64) for i in range(3))  # real crop lines, width, lines per side
    bg, lsb = scal[3], scal[4]
    K, M = Wt.shape
    He = M // 2
    line_ok = jnp.concatenate([jnp.arange(He) < He_r] * 2)  # (M,) points on real lines
    yi = Y.astype(jnp.int64)
    if mixed:
        cx, cy, a, b, th = (P[:, i : i + 1] for i in range(5))
        c, s_ = jnp.cos(th), jnp.sin(th)
        dx, dy = X - cx, Y - cy
        u, v = c * dx + s_ * dy, c * dy - s_ * dx
        rho = jnp.maximum(jnp.sqrt((u / a) ** 2 + (v / b) ** 2), 1e-9)
        gu, gv = u / (a * a * rho), v / (b * b * rho)
        gn = jnp.maximum(jnp.hypot(gu, gv), 1e-12)
        nx, ny = (c * gu - s_ * gv) / gn, (s_ * gu + c * gv) / gn
        da = -(u * u) / (a**3 * rho * gn)
        db = -(v * v) / (b**3 * rho * gn)
        dth = u * v * (1 / (a * a) - 1 / (b * b)) / (rho * gn)
        d = (rho - 1.0) / gn
        e = ell[:, None]
        shape = [jnp.where(e, da, da + db), jnp.where(e, db, 0.0), jnp.where(e, dth, 0.0)]
    else:
        dxx, dyy = X - P[:, 0:1], Y - P[:, 1:2]
        rr = jnp.sqrt(dxx * dxx + dyy * dyy) + 1e-12
        d = rr - P[:, 2:3]
        nx, ny = dxx / rr, dyy / rr
        shape = [jnp.full_like(d, -1.0)]
    s = jnp.maximum(rms, 0.15)[:, None]
    keep = (Wt > 0) & (d > -3 * s) & (d < 4 * s)
    w = jnp.where(ell[:, None], keep.astype(jnp.float64), Wt * keep)
    kf = keep.astype(jnp.float64)
    rows = jnp.arange(K)[:, None]
    lvl = level[rows, yi]
    # --- part 3
    base = yi * Ws + (jnp.arange(K) * (Hr * Ws))[:, None]
    xf = X.astype(jnp.int64)
    i0 = base + jnp.minimum(xf, Ws - 2)
    v0, v1 = Vf[i0].astype(jnp.float64), Vf[i0 + 1].astype(jnp.float64)  # float32 pixels, exact
    slope = jnp.abs(v1 - v0) + 1e-12
    j = jnp.argmax(keep, axis=1)
    k1 = jnp.arange(K)
    fr = (v0[k1, j] - bg + (v1[k1, j] - v0[k1, j]) * (X[k1, j] - xf[k1, j])) / (lvl[k1, j] + 1e-12)
    frac = jnp.minimum(jnp.maximum(fr, 0.05), 0.95)
    z = jax.scipy.special.ndtri(jnp.round(frac, 3))
    pdf = jnp.exp(-0.5 * z * z) / math.sqrt(2 * math.pi)
    sig_e = jnp.minimum(jnp.maximum(pdf * (lvl * kf).sum(1) / ((slope * kf).sum(1) + 1e-12), 0.3), 20.0)
    off = jnp.ceil(local_offset * sig_e).astype(jnp.int64)[:, None]
    cxi = P[:, :1].astype(jnp.int64)
    xin = jnp.concatenate([jnp.minimum(xf[:, :He] + (1 + off), cxi - 3), jnp.maximum(xf[:, He:] - off, cxi + 4)], 1)
    xin = jnp.minimum(jnp.maximum(xin, 1), Ws - 2)
    ib = base + xin
    loc = (Vf[ib - 1].astype(jnp.float64) + Vf[ib].astype(jnp.float64) + Vf[ib + 1].astype(jnp.float64)) / 3.0 - bg
    lim = 3 * sig_e[:, None]
    delta = jnp.minimum(jnp.maximum((frac[:, None] * (lvl - loc)) / slope, -lim), lim) * kf
    anx = jnp.abs(nx)
    eps_g = -delta * anx
    sep = (xin[:, He:] - xin[:, :He]).astype(jnp.float64)
    both = keep[:, :He] & keep[:, He:] & (sep >= 4)
    bf = both.astype(jnp.float64)
    rel = (loc[:, He:] - loc[:, :He]) / (lvl[:, :He] + 1e-12)
    ss = (bf * sep * sep).sum(1) + 1e-12
    g_rel = (bf * rel * sep).sum(1) / ss
    n_b = both.sum(1)
    var_g = (bf * (rel - g_rel[:, None] * sep) ** 2).sum(1) / jnp.maximum(n_b - 1, 1) / ss
    gmax = 0.5 / (jnp.where(line_ok[:He], sep, -jnp.inf).max(1) + 1)
    g_rel = jnp.minimum(jnp.maximum(g_rel, -gmax), gmax)
    chord = jnp.concatenate([X[:, He:] - X[:, :He]] * 2, 1)
    side = jnp.concatenate([jnp.full(He, 1.0), jnp.full(He, -1.0)])
    pat = (frac * sig_e / pdf)[:, None] * 0.5 * chord * side * anx * kf
    # --- part 2: band pattern (slope of ln level over the real lines, 0 at the first and last)
    Lb = level.shape[1]
    lines_ok = jnp.arange(Lb) < Hr
    lmax = jnp.where(lines_ok[None], level, -jnp.inf).max(1, keepdims=True)
    ln = jnp.log(jnp.maximum(level, 0.05 * lmax + 1e-12))
    inner = (jnp.arange(1, Lb - 1) < Hr - 1)[None]
    sl = jnp.zeros(ln.shape).at[:, 1:-1].set(jnp.where(inner, 0.5 * (ln[:, 2:] - ln[:, :-2]), 0.0))
    q = -ny * sl[rows, yi]
    # --- design
    p = 3 + len(shape)
    nh = 2 if elliptic_term else 0
    cols = [-nx, -ny, *shape, -q]
    if nh:
        circ = (~ell)[:, None]
        cols += [jnp.where(circ, nx * nx - ny * ny, 0.0), jnp.where(circ, 2 * nx * ny, 0.0)]
    Jh = jnp.stack(cols, -1)
    Zh = Jh * w[..., None]
    J, Z = Jh[..., :p], Zh[..., :p]
    if correct:
        eps_g = -g_rel[:, None] * pat
    dqe = jnp.stack([d * kf, q, eps_g, pat], -1)
    mT = lambda x: jnp.swapaxes(x, -1, -2)  # noqa: E731
    sums = jnp.matmul(mT(Zh), jnp.concatenate([Jh, Z, dqe], -1))
    Ah = sums[:, :, : p + nh] + 1e-9 * jnp.eye(p + nh)
    A = Ah[:, :p, :p]
    M2, v = sums[:, :p, p + nh : 2 * p + nh], sums[:, :p, 2 * p + nh :]
    if p > 4:
        nc = (~ell).astype(jnp.float64)
        A = A.at[:, 3, 3].add(nc).at[:, 4, 4].add(nc)
        Ah = Ah.at[:, 3, 3].add(nc).at[:, 4, 4].add(nc)
    # one inversion: A is Ah's leading block, Ap is A without the band column's coupling (its
    # inverse: A's leading block inverted, and 1 / A_pp)
    if nh:
        Ah = Ah.at[:, p:, p:].add(ell.astype(jnp.float64)[:, None, None] * jnp.eye(2))
        Ahi = _inv_spd(Ah)
        Ai = _drop_last(Ahi, 2)
    else:
        Ai = _inv_spd(A)
    Api = jnp.zeros_like(Ai).at[:, :-1, :-1].set(_drop_last(Ai, 1)).at[:, -1, -1].set(1.0 / A[:, -1, -1])
    Zn = Z * anx[..., None]
    M3 = jnp.matmul(mT(Zn), Zn)
    vdc = v[..., 0] - v[..., 2]
    beta = jnp.matmul(Ai, vdc[..., None])
    if nh:
        rh = sums[:, :, 2 * p + nh] - sums[:, :, 2 * p + nh + 2]
        bh = jnp.matmul(Ahi, rh[..., None])
        res = (d - eps_g - jnp.matmul(Jh, bh)[..., 0]) * kf
        u_h = -jnp.matmul(Api, sums[:, :p, p : p + nh])[:, :2]
        b_h = jnp.matmul(u_h, bh[:, p:])[..., 0]
    else:
        res = (d - eps_g - jnp.matmul(J, beta)[..., 0]) * kf
        b_h = jnp.zeros((K, 2))
    # --- part 1
    g = Zh * res[..., None]
    G = g[:, :He] + g[:, He:]
    Bsh = jnp.matmul(mT(G), G)
    Bs = Bsh[:, :p, :p]
    nl = (keep[:, :He] | keep[:, He:]).sum(1)
    npar = jnp.where(ell, 6, 4)
    corr = nl / jnp.maximum(nl - npar - (2 * (~ell) if elliptic_term else 0), 1)
    L2 = jnp.concatenate([Api[:, :2], Ai[:, -1:]], 1)
    Bq = jnp.matmul(jnp.matmul(L2, Bs), mT(L2)) * corr[:, None, None]
    Sn, var_kappa = Bq[:, :2, :2], Bq[:, 2, 2] + 1e-30
    ell_corr = bool(nh) and bool(elliptic_correction)
    if ell_corr:  # (where the harmonic is measured: its chi-square(2) beyond elliptic_chi2)
        Hc = Ahi[:, p:]
        Sc = jnp.matmul(jnp.matmul(Hc, Bsh), mT(Hc)) * corr[:, None, None] + 1e-30 * jnp.eye(nh)
        c = bh[:, p:, 0]
        det = Sc[:, 0, 0] * Sc[:, 1, 1] - Sc[:, 0, 1] * Sc[:, 1, 0]
        d2c = (Sc[:, 1, 1] * c[:, 0] ** 2 - 2 * Sc[:, 0, 1] * c[:, 0] * c[:, 1] + Sc[:, 0, 0] * c[:, 1] ** 2) / det
        apply_h = (~ell) & (d2c > elliptic_chi2) & (sig_e < elliptic_max_blur * P[:, 2])
        Lc = jnp.concatenate([Api[:, :2], jnp.zeros((K, 2, nh))], -1) - jnp.matmul(u_h, Hc)
        Sn = jnp.where(apply_h[:, None, None], jnp.matmul(jnp.matmul(Lc, Bsh), mT(Lc)) * corr[:, None, None], Sn)
    else:
        apply_h = jnp.zeros(K, bool)
    Pc = Api[:, :2]
    Pct = mT(Pc)
    aa = jnp.matmul(jnp.matmul(Pc, M2), Pct)
    tr_aga = jnp.einsum("kij,kjl,kil->k", Pc, M3, Pc)
    uv = -jnp.matmul(Pc, v)
    u_band, b_grad, b_fit, u_g = uv[..., 1], uv[..., 2], -uv[..., 0], uv[..., 3]
    dd = delta.reshape(2 * K, He)
    kd = keep.reshape(2 * K, He)
    kd = kd[:, 1:] & kd[:, :-1]
    ddd = (dd[:, 1:] - dd[:, :-1]) * kd
    var_delta = 0.5 * (ddd * ddd).reshape(K, -1).sum(1) / jnp.maximum(kd.reshape(K, -1).sum(1), 1)
    k0 = sig_e * sig_e
    v_post = 1.0 / (1.0 / var_kappa + 1.0 / (k0 * k0))
    kappa = jnp.maximum(v_post * (-beta[:, -1, 0] / var_kappa + 1.0 / k0), 0.0)
    usable = ok & (nl > npar) & jnp.isfinite(b_grad).all(1)
    shift = jnp.where(usable[:, None], -b_grad, 0.0) if correct else jnp.zeros((K, 2))
    shift = shift + jnp.where((usable & apply_h)[:, None], -b_h, 0.0)
    b = kappa[:, None] * u_band + b_fit + (0.0 if correct else b_grad)
    outer = lambda x: x[:, :, None] * x[:, None, :]  # noqa: E731
    Sb = outer(b) + v_post[:, None, None] * outer(u_band) + outer(jnp.where(apply_h[:, None], 0.0, b_h))
    if correct:
        Sb = Sb + var_g[:, None, None] * outer(u_g)
    else:
        Sb = Sb * jnp.maximum(1.0 - var_delta * tr_aga / (Sb[:, 0, 0] + Sb[:, 1, 1] + 1e-300), 0.0)[:, None, None]
    # --- part 4
    e_pt2 = e0_px**2 + (interp_px / (sig_e * sig_e)) ** 2
    if quantised:
        slope_m = lvl * (pdf / sig_e)[:, None] + 1e-12
        e_pt2 = e_pt2 + (lsb * lsb / 12) * (kf / (slope_m * slope_m)).sum(1) / jnp.maximum(keep.sum(1), 1)
    n_z = 2 * jnp.sqrt(jnp.sqrt(P[:, 2] * P[:, 3]))
    F = (e_pt2 * n_z)[:, None, None] * aa
    if local_coherence:
        n_i = jnp.minimum(anx / jnp.maximum(jnp.abs(ny), 1e-6), n_z[:, None])
        Zc = Z * jnp.sqrt(jnp.maximum(n_i - 1.0, 0.0))[..., None]
        Fl = e_pt2[:, None, None] * jnp.matmul(jnp.matmul(Pc, jnp.matmul(mT(Zc), Zc)), Pct)
        if readout_floor:
            Fl = Fl.at[:, 1, 1].add(jnp.maximum(F[:, 1, 1] - Fl[:, 1, 1], 0.0))
        F = Fl
    S = Sn + Sb + F
    S = jnp.where((ok & (nl > npar))[:, None, None], S, jnp.nan)
    return S, shift


def _program():
    global _PROGRAM
    if _PROGRAM is None:
        from occjax.compiled import exported_jit

        _PROGRAM = exported_jit(
            _kernel, static_argnames=("mixed", "quantised", "correct", "flags"), name="occjax.decode.centre_covariance"
        )
    return _PROGRAM


def centre_covariance(V, bg, Fe, Wt, P, rms, ell, ok, level, lsb, correct, flags):
    """The compiled :func:`occjax.decode.covariance.centre_covariance` of K regions (outline
    parameters already unpacked: P (K, 5), rms, ell, ok (K,)): (S (K, 2, 2), shift (K, 2))."""
    K, M = Wt.shape
    He = M // 2
    _, H, Ws = V.shape
    Kb, Hb, Lb = _bucket(K, 4), _bucket(He, 16), _bucket(H, 16)
    Vf = V.reshape(-1)
    Vp = np.zeros(_bucket(Vf.size, 4096), np.float32)  # (float32: a float64 copy costs more than the kernel)
    Vp[: Vf.size] = Vf
    pts = np.zeros((3, Kb, 2 * Hb))  # X, Y, weight; each side's lines padded on its own (weight 0)
    pts[0] = 1.0
    src = (Fe[..., 0], Fe[..., 1], Wt)
    for i in range(3):
        pts[i, :K, :He] = src[i][:, :He]
        pts[i, :K, Hb : Hb + He] = src[i][:, He:]
    reg = np.zeros((Kb, 8))  # cx, cy, a, b, angle, rms, ellipse, usable; padding: unit circles, unusable
    reg[:, 2:4] = reg[:, 5] = 1.0
    reg[:K, :5], reg[:K, 5], reg[:K, 6], reg[:K, 7] = P, rms, ell, ok
    lev = np.zeros((Kb, Lb))
    lev[:K, :H] = level
    scal = np.array([H, Ws, He, bg, lsb], np.float64)
    S, shift = _program()(
        Vp, pts, reg, lev, scal, mixed=bool(ell.any()), quantised=bool(lsb), correct=bool(correct), flags=flags
    )
    return np.asarray(S)[:K], np.asarray(shift)[:K]

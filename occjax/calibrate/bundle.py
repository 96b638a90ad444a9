"""Bundle adjustment of shared intrinsics from many frames of a known LED map.

Model: the camera model of :mod:`occjax.geometry.camera` (OpenCV conventions). Frame ``i`` has
its own pose ``(rvec_i, tvec_i)`` (6 dof); all frames share ``theta = (f, cx, cy, k1, k2, p1, p2,
k3)`` (:data:`THETA`: square pixels, fx = fy = f; OpenCV's radial-tangential distortion), each
free or fixed (``free`` mask). Residuals are the reprojection errors of the LED discs' outline
centres (what the decoder measures) divided by their per-point sigma: ``e_il = (centre(X_il;
pose_i, theta) - uv_il) / sigma_il`` (2-vector, px / px), with
:func:`occjax.geometry.rolling_shutter.outline_centre_px` (the perspective offset of a tilted disc,
and through the lens the second-order term of its distorted outline); the Jacobians are
forward-mode derivatives of that same function.

Solver: Levenberg-Marquardt written with ``jax.lax.while_loop``. The normal equations have the
arrow structure ``[[U_1 .. 0, W_1], .., [W_1^T .., V]]`` (U_i 6x6 per frame, V 8x8 shared); each
step eliminates the poses (Schur complement ``S = V - sum_i W_i^T U_i^-1 W_i``, the 6x6 solves
batched with ``vmap``), solves the shared system for ``dtheta`` and back-substitutes the poses, so
a step costs O(frames). Robust losses (Huber, Cauchy) are applied as iteratively reweighted least
squares on the per-point normalised residual norm. The same blocks give the Fisher information
and the marginal covariance of ``theta`` (:func:`occjax.geometry.crlb.schur_complement`), see
:mod:`occjax.calibrate.identifiability`.

Array shapes: ``world (F, L, 3)`` m (or ``(L, 3)``, broadcast), ``uv (F, L, 2)`` px,
``mask (F, L)`` bool (LED l seen in frame i), ``sigma (F, L)`` px, ``rvecs, tvecs (F, 3)``.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from occjax.geometry import skew as _hat
from occjax.geometry import so3_exp, so3_log
from occjax.geometry.camera import DISTORTION_TERMS, RadialTangential, pinhole, project_camera_points
from occjax.geometry.crlb import schur_complement
from occjax.geometry.rolling_shutter import outline_centre_px

LOSSES = ("linear", "huber", "cauchy")
THETA = ("f", "cx", "cy", *DISTORTION_TERMS)
N_THETA = len(THETA)


def camera_of(theta, lens: bool = True):
    """The :class:`~occjax.geometry.camera.Camera` of a theta vector (8,); ``lens=False``: a pinhole
    (theta's distortion terms ignored, exact when they are 0 and fixed; see :func:`uses_lens`)."""
    if not lens:
        return pinhole(theta[0], theta[1], theta[2])
    return pinhole(theta[0], theta[1], theta[2], distortion=RadialTangential(*(theta[k] for k in range(3, 8))))


def uses_lens(theta, free) -> bool:
    """Whether a solve needs the lens model: a distortion term is free or non-zero. Else the pinhole
    path is exact and compiles to a much smaller program (the lens outline centre needs the
    distortion's second derivatives, and the Jacobians differentiate those again)."""
    try:
        return bool(np.any(np.asarray(free)[3:] != 0) or np.any(np.asarray(theta)[3:] != 0))
    except jax.errors.TracerArrayConversionError:  # traced: decide nothing, keep the full model
        return True


def theta_vector(f, cx, cy, distortion=(0.0, 0.0, 0.0, 0.0, 0.0)):
    """theta (8,) from the focal length, principal point and OpenCV (k1, k2, p1, p2, k3)."""
    d = [float(v) for v in distortion] + [0.0] * (5 - len(distortion))
    return jnp.array([f, cx, cy, *d], jnp.float64)


def free_mask(fit_principal_point=False, fit_distortion=()):
    """The ``free`` vector (8,) of theta: f always, (cx, cy) if asked, the named distortion terms."""
    bad = set(fit_distortion) - set(DISTORTION_TERMS)
    if bad:
        raise ValueError(
            f"fit_distortion: unknown coefficient(s) {sorted(bad)}; choose from {', '.join(DISTORTION_TERMS)}"
        )
    return jnp.array(
        [1.0, float(fit_principal_point), float(fit_principal_point)]
        + [float(k in fit_distortion) for k in DISTORTION_TERMS]
    )


def _point_residual(d6, theta, P, t, uv, s, n, r, lens=True):
    """Normalised residual (2,) of one point; pose perturbation d6 = (d_rot, d_t), left-multiplicative:
    ``X_c = exp(d_rot) P + t + d_t`` with ``P = R X``; n = R n_w the LED's normal, r its radius
    (the centre of the disc's image outline through the lens is projected,
    :func:`~occjax.geometry.rolling_shutter.outline_centre_px`)."""
    dR = so3_exp(d6[:3])
    Xc = dR @ P + t + d6[3:]
    return (outline_centre_px(Xc, dR @ n, r, camera_of(theta, lens)) - uv) / s


@functools.cache
def _point_terms(lens: bool):
    """Residual and Jacobians (pose, theta) of every point, vmapped over frames, then points."""
    f = functools.partial(_point_residual, lens=lens)
    return jax.vmap(
        jax.vmap(
            lambda P, t, uv, s, theta, n, r: (
                f(jnp.zeros(6), theta, P, t, uv, s, n, r),
                jax.jacfwd(f, 0)(jnp.zeros(6), theta, P, t, uv, s, n, r),
                jax.jacfwd(f, 1)(jnp.zeros(6), theta, P, t, uv, s, n, r),
            ),
            in_axes=(0, None, 0, 0, None, None, 0),
        ),
        in_axes=(0, 0, 0, 0, None, 0, 0),
    )


NORMAL_W = (0.0, 0.0, -1.0)  # the LEDs face down (ceiling), as in the geometry package


def _radius(radius, uv):
    return (
        jnp.zeros(uv.shape[:2]) if radius is None else jnp.broadcast_to(jnp.asarray(radius, jnp.float64), uv.shape[:2])
    )


def terms(R, t, theta, world, uv, sigma, radius=None, lens=True):
    """Normalised residuals and Jacobians for all points.

    R (F, 3, 3), t (F, 3) world-to-camera; theta (8,); world (F, L, 3); uv (F, L, 2); sigma (F, L);
    radius (F, L) m the LED discs' radii (None: 0, the LED centres are projected).
    The pose perturbation is left-multiplicative, ``R <- exp(d) R``, ``t <- t + dt``. Returns
    r (F, L, 2), Jp (F, L, 2, 6), Jt (F, L, 2, 8).
    """
    P = jnp.einsum("fij,flj->fli", R, world)
    n = R @ jnp.asarray(NORMAL_W, jnp.float64)
    return _point_terms(lens)(P, t, uv, sigma, theta, n, _radius(radius, uv))


def project_point(pose, theta, X):
    """One LED centre: pose (6,) = (rvec, tvec), theta (8,), X (3,) m -> (2,) px."""
    return project_camera_points(so3_exp(pose[:3]) @ X + pose[3:], camera_of(theta))


def residuals_R(R, t, theta, world, uv, sigma, mask, radius=None, lens=True):
    """Normalised residuals (F, L, 2) for rotation-matrix poses, zero where not observed."""
    Xc = jnp.einsum("fij,flj->fli", R, world) + t[:, None]
    n = (R @ jnp.asarray(NORMAL_W, jnp.float64))[:, None, :]
    centre = jax.vmap(jax.vmap(outline_centre_px, (0, 0, 0, None)), (0, 0, 0, None))
    r = (centre(Xc, jnp.broadcast_to(n, Xc.shape), _radius(radius, uv), camera_of(theta, lens)) - uv) / sigma[..., None]
    return jnp.where(mask[..., None], r, 0.0)


def residuals(poses, theta, world, uv, sigma, mask, radius=None):
    """Normalised residuals (F, L, 2) for poses (F, 6) = (rvec, tvec), zero where not observed."""
    world = jnp.broadcast_to(world, uv.shape[:2] + (3,))
    lens = uses_lens(theta, np.zeros(N_THETA))
    return residuals_R(so3_exp(poses[:, :3]), poses[:, 3:], theta, world, uv, sigma, mask, radius, lens)


def robust_weight(e, loss: str, k: float):
    """IRLS weight of a point with normalised residual norm ``e`` (>= 0)."""
    if loss == "linear":
        return jnp.ones_like(e)
    if loss == "huber":
        return jnp.where(e <= k, 1.0, k / jnp.maximum(e, 1e-300))
    if loss == "cauchy":
        return 1.0 / (1.0 + (e / k) ** 2)
    raise ValueError(f"loss must be one of {LOSSES}, got {loss!r}")


def robust_cost(e, loss: str, k: float):
    """rho(e) summed over points; rho(e) = e^2 for the linear loss (so cost = chi^2)."""
    if loss == "linear":
        return e**2
    if loss == "huber":
        return jnp.where(e <= k, e**2, 2.0 * k * e - k**2)
    if loss == "cauchy":
        return k**2 * jnp.log1p((e / k) ** 2)
    raise ValueError(f"loss must be one of {LOSSES}, got {loss!r}")


def gravity_prior_terms(R, g_imu, w_imu):
    """IMU roll/pitch prior as residuals on the camera-frame 'up' vector ``g = R e_z`` (yaw-free).

    g_imu (F, 3) from the IMU attitude, w_imu (F,) = 1 / sigma_rad^2 (0: no prior). Returns
    r (F, 3) and the Jacobian w.r.t. the rotation perturbation (F, 3, 3) = -[g]_x sqrt(w)."""
    g = R[:, :, 2]
    sw = jnp.sqrt(w_imu)[:, None]
    return (g - g_imu) * sw, -_hat(g) * sw[..., None]


def normal_blocks(R, t, theta, world, uv, sigma, mask, weights, free, g_imu=None, w_imu=None, radius=None, lens=True):
    """Blocks of the (weighted) normal equations J^T W J, J^T W r.

    Returns U (F, 6, 6), W (F, 6, 8), V (8, 8), g_pose (F, 6), g_theta (8,), r (F, L, 2).
    ``weights`` (F, L) are the IRLS weights (0 where unobserved); ``free`` (8,) marks the free
    intrinsics (fixed ones get zero Jacobian columns).
    """
    r, Jp, Jt = terms(R, t, theta, world, uv, sigma, radius, lens)
    w = jnp.where(mask, weights, 0.0)
    r = jnp.where(mask[..., None], r, 0.0)
    Jt = Jt * free
    U = jnp.einsum("fl,flki,flkj->fij", w, Jp, Jp)
    W = jnp.einsum("fl,flki,flkj->fij", w, Jp, Jt)
    V = jnp.einsum("fl,flki,flkj->ij", w, Jt, Jt)
    gp = jnp.einsum("fl,flki,flk->fi", w, Jp, r)
    gt = jnp.einsum("fl,flki,flk->i", w, Jt, r)
    if g_imu is not None:
        rg, Jg = gravity_prior_terms(R, g_imu, w_imu)
        U = U.at[:, :3, :3].add(jnp.einsum("fki,fkj->fij", Jg, Jg))
        gp = gp.at[:, :3].add(jnp.einsum("fki,fk->fi", Jg, rg))
    return U, W, V, gp, gt, r


def schur_solve(U, W, V, gp, gt, free, lam):
    """Damped solve of the arrow system for (dpose (F, 6), dtheta (8,)); step = -solution.

    Damping is Marquardt's (lam * diag); fixed intrinsics get a unit diagonal so they stay put.
    """
    eye6 = jnp.eye(6)
    Ud = U + lam * (U * eye6 + 1e-12 * eye6)
    Vd = V + lam * (V * jnp.eye(N_THETA)) + jnp.diag(1.0 - free) + 1e-12 * jnp.eye(N_THETA)
    Uinv_W = jnp.linalg.solve(Ud, W)  # (F, 6, 3)
    Uinv_g = jnp.linalg.solve(Ud, gp[..., None])[..., 0]  # (F, 6)
    S = Vd - jnp.einsum("fki,fkj->ij", W, Uinv_W)
    rhs = gt - jnp.einsum("fki,fk->i", W, Uinv_g)
    dtheta = jnp.linalg.solve(S, rhs) * free
    dpose = Uinv_g - jnp.einsum("fij,j->fi", Uinv_W, dtheta)
    return -dpose, -dtheta


def marginal_cov_theta(U, W, V, free):
    """Covariance of theta marginalised over all poses: (S)^-1 restricted to the free intrinsics
    (fixed rows/columns are zero). Uses pseudo-inverses of near-singular pose blocks."""
    S = schur_complement(U, W, V)
    S = S * jnp.outer(free, free) + jnp.diag(1.0 - free)
    cov = jnp.linalg.inv(S)
    return cov * jnp.outer(free, free), S


def _loss_code(loss):
    if loss not in LOSSES:
        raise ValueError(f"loss must be one of {LOSSES}, got {loss!r}")
    return LOSSES.index(loss)


def _rho_w(e, code, k):
    """(rho, weight) for a traced loss code (one compiled solver for all losses)."""
    rho = jnp.stack([robust_cost(e, name, k) for name in LOSSES])
    w = jnp.stack([robust_weight(e, name, k) for name in LOSSES])
    return rho[code], w[code]


def lm_solve(
    poses0,
    theta0,
    world,
    uv,
    sigma,
    mask,
    free,
    *,
    loss="linear",
    k=2.0,
    max_iter=100,
    tol=1e-10,
    g_imu=None,
    w_imu=None,
    radius=None,
):
    """Levenberg-Marquardt over (poses, theta). poses0 (F, 6) = (rvec, tvec); radius (F, L) m: the
    LED discs' radii (their outline centres are projected, :func:`~occjax.geometry.rolling_shutter.outline_centre_px`; None: 0).

    Optional IMU prior: g_imu (F, 3) camera-frame up vectors, w_imu (F,) = 1/sigma^2 (rad^-2),
    see :func:`gravity_prior_terms` (kept quadratic whatever the loss).

    Returns a dict with poses (F, 6), R (F, 3, 3), theta (8,), cost, n_iter, converged,
    w (F, L) final IRLS weights, r (F, L, 2) normalised residuals.
    """
    world = jnp.broadcast_to(jnp.asarray(world), uv.shape[:2] + (3,))
    F = uv.shape[0]
    g_imu = jnp.zeros((F, 3)) if g_imu is None else jnp.asarray(g_imu, jnp.float64)
    w_imu = jnp.zeros(F) if w_imu is None else jnp.asarray(w_imu, jnp.float64)
    return _lm(
        poses0,
        theta0,
        world,
        uv,
        sigma,
        mask,
        jnp.asarray(free, jnp.float64),
        _loss_code(loss),
        k,
        max_iter,
        tol,
        g_imu,
        w_imu,
        _radius(radius, uv),
        lens=uses_lens(theta0, free),
    )


@functools.partial(jax.jit, static_argnames=("lens",))
def _lm(poses0, theta0, world, uv, sigma, mask, free, code, k, max_iter, tol, g_imu, w_imu, radius, lens=True):
    def cost_and_w(R, t, theta):
        r = residuals_R(R, t, theta, world, uv, sigma, mask, radius, lens)
        e = jnp.sqrt(jnp.sum(r**2, -1))
        rho, w = _rho_w(e, code, k)
        prior = jnp.sum(gravity_prior_terms(R, g_imu, w_imu)[0] ** 2)
        return jnp.sum(jnp.where(mask, rho, 0.0)) + prior, jnp.where(mask, w, 0.0)

    R0, t0 = so3_exp(poses0[:, :3]), poses0[:, 3:]
    c0, w0 = cost_and_w(R0, t0, theta0)

    def cond(s):
        return (s["it"] < max_iter) & ~s["done"]

    def body(s):
        U, W, V, gp, gt, _ = normal_blocks(
            s["R"], s["t"], s["theta"], world, uv, sigma, mask, s["w"], free, g_imu, w_imu, radius, lens
        )
        dpose, dtheta = schur_solve(U, W, V, gp, gt, free, s["lam"])
        R_n = so3_exp(dpose[:, :3]) @ s["R"]
        t_n, theta_n = s["t"] + dpose[:, 3:], s["theta"] + dtheta
        c_n, w_n = cost_and_w(R_n, t_n, theta_n)
        ok = jnp.isfinite(c_n) & (c_n <= s["cost"])
        rel = (s["cost"] - c_n) / jnp.maximum(s["cost"], 1e-300)
        step = jnp.max(jnp.abs(dtheta / jnp.maximum(jnp.abs(s["theta"]), 1.0)))
        small = ok & ((rel < tol) | (step < 1e-12))
        return dict(
            R=jnp.where(ok, R_n, s["R"]),
            t=jnp.where(ok, t_n, s["t"]),
            theta=jnp.where(ok, theta_n, s["theta"]),
            cost=jnp.where(ok, c_n, s["cost"]),
            w=jnp.where(ok, w_n, s["w"]),
            lam=jnp.clip(jnp.where(ok, s["lam"] / 3.0, s["lam"] * 4.0), 1e-12, 1e12),
            it=s["it"] + 1,
            done=small | (s["lam"] >= 1e12),
            conv=small,
        )

    s0 = dict(R=R0, t=t0, theta=theta0, cost=c0, w=w0, lam=jnp.asarray(1e-3), it=0, done=False, conv=False)
    s = jax.lax.while_loop(cond, body, s0)
    r = residuals_R(s["R"], s["t"], s["theta"], world, uv, sigma, mask, radius, lens)
    poses = jnp.concatenate([so3_log(s["R"]), s["t"]], 1)
    return dict(
        poses=poses, R=s["R"], theta=s["theta"], cost=s["cost"], n_iter=s["it"], converged=s["conv"], w=s["w"], r=r
    )


def covariance(poses, theta, world, uv, sigma, mask, free, R=None, g_imu=None, w_imu=None, radius=None):
    """Fisher-information covariance at a solution (unit weights on the observed points).

    poses (F, 6) = (rvec, tvec) (or give ``R`` (F, 3, 3) to avoid so3_exp/log round trips).
    Returns dict: cov_theta (8, 8), S (8, 8) Schur complement, U (F, 6, 6), W (F, 6, 8),
    depth (F,) mean camera-frame depth of the observed LEDs (m), corr_f_depth (F,),
    sigma_depth (F,) m.
    """
    world = jnp.broadcast_to(jnp.asarray(world), uv.shape[:2] + (3,))
    poses = jnp.asarray(poses)
    R = so3_exp(poses[:, :3]) if R is None else R
    F = uv.shape[0]
    g_imu = jnp.zeros((F, 3)) if g_imu is None else jnp.asarray(g_imu, jnp.float64)
    w_imu = jnp.zeros(F) if w_imu is None else jnp.asarray(w_imu, jnp.float64)
    free = jnp.asarray(free, jnp.float64)
    lens = uses_lens(theta, free)
    return _cov(R, poses[:, 3:], theta, world, uv, sigma, mask, free, g_imu, w_imu, _radius(radius, uv), lens=lens)


@functools.partial(jax.jit, static_argnames=("lens",))
def _cov(R, t, theta, world, uv, sigma, mask, free, g_imu, w_imu, radius, lens=True):
    w = mask.astype(jnp.float64)
    U, W, V, _, _, _ = normal_blocks(R, t, theta, world, uv, sigma, mask, w, free, g_imu, w_imu, radius, lens)
    cov_t, S = marginal_cov_theta(U, W, V, free)
    P = jnp.einsum("fij,flj->fli", R, world)
    m = w / jnp.maximum(jnp.sum(w, 1, keepdims=True), 1.0)
    d = jnp.sum(m * (P[..., 2] + t[:, None, 2]), 1)
    # gradient of the mean depth w.r.t. (d_rot, d_t): dz/dd = -(hat(P))[2, :] = (P_y, -P_x, 0)
    g_rot = jnp.stack([jnp.sum(m * P[..., 1], 1), -jnp.sum(m * P[..., 0], 1), jnp.zeros_like(d)], -1)
    g = jnp.concatenate([g_rot, jnp.broadcast_to(jnp.array([0.0, 0.0, 1.0]), g_rot.shape)], -1)
    Uinv = jnp.linalg.pinv(U, hermitian=True)
    UW = jnp.einsum("fij,fjk->fik", Uinv, W)  # (F, 6, 3)
    cov_pt = -jnp.einsum("fik,kl->fil", UW, cov_t)  # cov(pose_i, theta) (F, 6, 3)
    var_p = Uinv + jnp.einsum("fik,kl,fjl->fij", UW, cov_t, UW)
    var_d = jnp.einsum("fi,fij,fj->f", g, var_p, g)
    cov_fd = jnp.einsum("fi,fi->f", g, cov_pt[:, :, 0])
    sd = jnp.sqrt(jnp.maximum(var_d, 0.0))
    corr = cov_fd / jnp.maximum(sd * jnp.sqrt(jnp.maximum(cov_t[0, 0], 0.0)), 1e-300)
    return dict(cov_theta=cov_t, S=S, U=U, W=W, depth=d, corr_f_depth=corr, sigma_depth=sd)

"""Joint pose + focal-length solver: reprojection of LED centres, gyroscope priors, focal prior.

Model (conventions of :mod:`occjax.geometry`): ``R_cw = exp([delta]) R0`` (local increment on the
init rotation R0, NaN-safe at 0), camera centre ``C`` (world m), ``f = f_ref exp(phi)`` (fx = fy),
optional principal-point offsets ``(cx, cy) = (cx0, cy0) + f_ref (pu, pv)``. Whitened residuals:

- reprojection ``(project(L_i) - u_i) / pixel_sigma`` for each valid LED (optional robust loss,
  Huber or Cauchy per point, scale in pixels),
- gyroscope ``wrap(roll - roll_imu) / imu_sigma`` and the same for pitch (yaw is free),
- focal prior ``(f - mean) / sigma``.

Solved by optimistix Levenberg-Marquardt (``throw=False``; a status per frame), batched with
``jit(vmap)`` over frames with padded LEDs (``mask``). Covariance is the Laplace approximation
``(J^T J)^-1`` of the whitened residuals at the solution, reported in physical parameters
``[delta (3) rad, position (3) m, focal px, (cx px, cy px)]``. Gradients through the solve use
optimistix's implicit adjoint; the init is stop-gradiented.
"""

from __future__ import annotations

from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from occjax.compiled import exported_jit
from occjax.geometry.padding import bucket
from occjax.geometry.pose_init import homography_init, similarity_init
from occjax.geometry.rotation import R_wc_to_attitude, so3_exp, so3_log
from occjax.geometry.status import Status, status_name

MAX_COND = 1e14
_SOLVERS = {"lm": optx.LevenbergMarquardt, "dogleg": optx.Dogleg, "gn": optx.GaussNewton}
DEFAULT_FOCAL_PX = 1000.0


class SolveConfig(NamedTuple):
    """Static solver options (hashable; one compilation per distinct config)."""

    estimate_focal: bool = True
    estimate_pp: bool = False
    robust: str | None = None  # None | "huber" | "cauchy"
    robust_scale_px: float = 2.0
    max_steps: int = 100
    rtol: float = 1e-8
    atol: float = 1e-8
    method: str = "lm"  # optimistix "lm" (LevenbergMarquardt), "dogleg", "gn"; or "fast" (see marquardt)

    @property
    def n_params(self):
        return 6 + int(self.estimate_focal) + 2 * int(self.estimate_pp)


class FrameData(NamedTuple):
    """Dynamic inputs of one frame (leading batch dims under vmap)."""

    image_points: jnp.ndarray  # (N, 2) px
    led_world: jnp.ndarray  # (N, 3) m
    mask: jnp.ndarray  # (N,) bool
    focal_px: jnp.ndarray  # () known focal, or initial guess when estimated
    focal_prior: jnp.ndarray  # (2,) mean px, 1/sigma (0: no prior)
    imu_rp: jnp.ndarray  # (2,) roll, pitch rad
    imu_w: jnp.ndarray  # () 1/imu_sigma (0: no IMU)
    pixel_sigma: jnp.ndarray  # () px
    cx: jnp.ndarray  # () px
    cy: jnp.ndarray  # () px
    use_h_focal: jnp.ndarray  # () bool: take the focal init from the homography when valid


class FrameSolution(eqx.Module):
    """Per-frame result (leading batch dim B in :func:`solve_batch`)."""

    position_m: jnp.ndarray  # (3,) camera centre, world m
    rvec: jnp.ndarray  # (3,) world->camera (OpenCV)
    tvec: jnp.ndarray  # (3,) world->camera (OpenCV), m
    focal_px: jnp.ndarray  # ()
    cx: jnp.ndarray  # ()
    cy: jnp.ndarray  # ()
    cov: jnp.ndarray  # (k, k) [delta rad (3), position m (3), focal px, (cx, cy) px]
    sigma_position_m: jnp.ndarray  # (3,)
    sigma_focal_px: jnp.ndarray  # () (0 when focal is known)
    status: jnp.ndarray  # int32 Status code
    n_iter: jnp.ndarray  # int32 LM steps
    rms_px: jnp.ndarray  # () RMS reprojection error over valid LEDs
    cond: jnp.ndarray  # () condition number of J^T J (column-scaled)

    @property
    def status_str(self):
        return status_name(self.status)


# ---------------------------------------------------------------- model


def _unpack(p, args, config):
    """Parameters -> (R_cw, C, f, cx, cy).

    p = [delta (3), m (2), zeta, (psi), (pu, pv)]: the LED centroid P0 sits at camera-frame
    t = Z (a, b, 1) with Z = Z_ref e^zeta, f = f_ref e^(psi + zeta) (f / Z carries psi, so the
    near-degenerate f-depth direction is the straight line along zeta), a = m_x f_ref / f.
    """
    data, R0, f_ref, P0, Z_ref = args
    R = so3_exp(p[:3]) @ R0
    Z = Z_ref * jnp.exp(p[5])
    k = 6
    if config.estimate_focal:
        f = f_ref * jnp.exp(p[k] + p[5])
        k += 1
    else:
        f = data.focal_px
    ab = p[3:5] * f_ref / f
    t = Z * jnp.concatenate([ab, jnp.ones(1)])
    C = P0 - R.T @ t
    cx, cy = data.cx, data.cy
    if config.estimate_pp:
        cx, cy = cx + f_ref * p[k], cy + f_ref * p[k + 1]
    return R, C, f, cx, cy


def physical(p, args, config):
    """[delta (3) rad, position (3) m, (focal px), (cx, cy px)] of parameters p (same length)."""
    R, C, f, cx, cy = _unpack(p, args, config)
    out = [p[:3], C]
    if config.estimate_focal:
        out.append(f[None])
    if config.estimate_pp:
        out.append(jnp.stack([cx, cy]))
    return jnp.concatenate(out)


def setup(data, config, R0, C0, f0):
    """Solver args and the start p0 for an initial pose (R0 world->camera, C0 m, f0 px)."""
    f_ref = f0 if config.estimate_focal else data.focal_px
    w = data.mask.astype(jnp.float64)
    P0 = jnp.sum(data.led_world * w[:, None], 0) / jnp.maximum(jnp.sum(w), 1.0)
    t0 = R0 @ (P0 - C0)
    Z_ref = jnp.where(t0[2] > 1e-6, t0[2], jnp.maximum(jnp.abs(t0[2]), 1e-3))
    ab0 = t0[:2] / Z_ref
    p0 = jnp.concatenate([jnp.zeros(3), ab0, jnp.zeros(config.n_params - 5)])
    return (data, R0, f_ref, P0, Z_ref), p0


def _project(R, C, f, cx, cy, led_world, mask):
    Xc = (led_world - C) @ R.T
    z = jnp.where(mask, Xc[:, 2], 1.0)
    z = jnp.where(jnp.abs(z) < 1e-9, 1e-9, z)
    uv = f * Xc[:, :2] / z[:, None] + jnp.stack([cx, cy])
    return uv, Xc[:, 2]


def _wrap(a):
    return jnp.arctan2(jnp.sin(a), jnp.cos(a))


def _robust_scale(e, config, pixel_sigma):
    """Per-point factor sqrt(rho(s) / s), s = |e|^2 (whitened), so sum(scaled^2) = sum rho."""
    if config.robust is None:
        return jnp.ones(e.shape[0])
    k = config.robust_scale_px / pixel_sigma
    s = jnp.sum(e * e, -1)
    ss = jnp.where(s > 1e-12, s, 1.0)
    if config.robust == "huber":
        rho = jnp.where(ss <= k * k, ss, 2.0 * k * jnp.sqrt(ss) - k * k)
    elif config.robust == "cauchy":
        rho = k * k * jnp.log1p(ss / (k * k))
    else:
        raise ValueError(f"solve: robust must be None, 'huber' or 'cauchy', got {config.robust!r}")
    return jnp.where(s > 1e-12, jnp.sqrt(rho / ss), 1.0)


def residuals(p, args, config):
    """Whitened residual vector (2N + 3,) for parameters ``p`` (k,)."""
    data = args[0]
    R, C, f, cx, cy = _unpack(p, args, config)
    uv, _ = _project(R, C, f, cx, cy, data.led_world, data.mask)
    e = (uv - data.image_points) / data.pixel_sigma
    e = e * _robust_scale(e, config, data.pixel_sigma)[:, None]
    e = jnp.where(data.mask[:, None], e, 0.0)
    roll, pitch, _ = R_wc_to_attitude(R.T)
    imu = data.imu_w * _wrap(jnp.stack([roll, pitch]) - data.imu_rp)
    fp = (f - data.focal_prior[0]) * data.focal_prior[1]
    return jnp.concatenate([e.ravel(), imu, fp[None]])


# ---------------------------------------------------------------- init


def initial_guess(data, config):
    """Closed-form init: homography (>= 4 LEDs) or tilt-compensated similarity, lower cost wins.

    Returns (R0 (3, 3), C0 (3,), f0 ()).
    """
    d = jax.tree_util.tree_map(jax.lax.stop_gradient, data)
    roll = jnp.where(d.imu_w > 0, d.imu_rp[0], 0.0)
    pitch = jnp.where(d.imu_w > 0, d.imu_rp[1], 0.0)
    Rh, Ch, fh, okh = homography_init(
        d.image_points, d.led_world, d.mask, d.focal_px, d.cx, d.cy, config.estimate_focal
    )
    fh = jnp.where(d.use_h_focal, fh, d.focal_px)
    Rs, Cs, fs, oks = similarity_init(d.image_points, d.led_world, d.mask, d.focal_px, d.cx, d.cy, roll, pitch)

    def cost(R, C, f):
        uv, z = _project(R, C, f, d.cx, d.cy, d.led_world, d.mask)
        e = jnp.where(d.mask[:, None], uv - d.image_points, 0.0)
        c = jnp.sum(e * e) + 1e12 * jnp.sum(d.mask & (z <= 0))
        return jnp.where(jnp.isfinite(c), c, jnp.inf)

    ch = jnp.where(okh, cost(Rh, Ch, fh), jnp.inf)
    cs = jnp.where(oks, cost(Rs, Cs, fs), jnp.inf)
    use_h = ch < cs
    R0 = jnp.where(use_h, Rh, Rs)
    C0 = jnp.where(use_h, Ch, Cs)
    f0 = jnp.where(use_h, fh, fs)
    R0 = jnp.where(jnp.all(jnp.isfinite(R0)), R0, jnp.eye(3))
    C0 = jnp.where(jnp.all(jnp.isfinite(C0)), C0, 0.0)
    return R0, C0, f0


# ---------------------------------------------------------------- solve


def marquardt(fn, p0, args, max_steps, rtol):
    """Levenberg-Marquardt with Marquardt's diagonal scaling on the normal equations (k x k).

    For throughput (``method="fast"``): GN-like steps once the damping has dropped, a while loop that
    stops when the relative step is below ``rtol`` (under vmap: when every frame has). Forward-mode
    differentiable only (use the optimistix methods for the implicit adjoint).
    Returns (p, n_steps, converged, residual at p, Jacobian at p).
    """

    def lin(p):
        r = fn(p, args)
        J = jax.jacfwd(fn)(p, args)
        return r, J

    r0, J0 = lin(p0)
    state = (p0, r0, J0, jnp.sum(r0 * r0), jnp.asarray(1e-6), jnp.asarray(0), jnp.asarray(False))

    def cond(s):
        return (s[5] < max_steps) & ~s[6]

    def body(s):
        p, r, J, cost, lam, k, _ = s
        H = J.T @ J
        g = J.T @ r
        D = jnp.diag(H) + 1e-12 * jnp.max(jnp.diag(H))
        step = jnp.linalg.solve(H + lam * jnp.diag(D), -g)
        p_new = p + step
        r_new, J_new = lin(p_new)
        c_new = jnp.sum(r_new * r_new)
        acc = jnp.isfinite(c_new) & (c_new <= cost)
        small = jnp.sqrt(jnp.sum(step**2)) <= rtol * (jnp.sqrt(jnp.sum(p**2)) + rtol)
        gcos = jnp.max(jnp.abs(g) / jnp.sqrt(D * jnp.maximum(cost, 1e-300)))
        done = (small | (acc & (cost - c_new <= 1e-14 * cost)) | (gcos < 1e-9)) & jnp.isfinite(cost)
        sel = lambda a, b: jnp.where(acc, a, b)
        lam = jnp.clip(jnp.where(acc, lam * 0.1, lam * 10.0), 1e-12, 1e9)
        return (sel(p_new, p), sel(r_new, r), sel(J_new, J), sel(c_new, cost), lam, k + 1, done)

    p, r, J, _, _, k, done = jax.lax.while_loop(cond, body, state)
    return p, k, done, r, J


def _solve_one(data, config, R0=None, C0=None, f0=None):
    if R0 is None:
        R0, C0, f0 = initial_guess(data, config)
    args, p0 = setup(data, config, R0, C0, f0)
    fn = lambda p, a: residuals(p, a, config)
    if config.method == "fast":
        p, n_steps, ok_lm, r, J = marquardt(fn, p0, args, config.max_steps, config.rtol)
    else:
        solver = _SOLVERS[config.method](rtol=config.rtol, atol=config.atol)
        sol = optx.least_squares(fn, solver, p0, args=args, max_steps=config.max_steps, throw=False)
        p, n_steps, ok_lm = sol.value, sol.stats["num_steps"], sol.result == optx.RESULTS.successful
        J = jax.jacfwd(fn)(p, args)
        r = fn(p, args)
    R, C, f, cx, cy = _unpack(p, args, config)
    # Laplace covariance: (J^T J)^-1 in p, mapped to physical parameters by G = d phys / d p
    G = jax.jacfwd(physical)(p, args, config)
    Jphys = jnp.linalg.solve(G.T, J.T).T  # d r / d phys
    dsc = jnp.sqrt(jnp.clip(jnp.sum(Jphys**2, 0), 1e-300))
    Jn = Jphys / dsc
    H = Jn.T @ Jn
    ev, V = jnp.linalg.eigh(H)
    cond = ev[-1] / jnp.maximum(ev[0], ev[-1] * 1e-300)
    inv_ev = jnp.where(ev > ev[-1] * 1e-15, 1.0 / jnp.where(ev > 0, ev, 1.0), 0.0)  # pseudo-inverse
    cov = (V * inv_ev) @ V.T / dsc[:, None] / dsc[None, :]
    sig = jnp.sqrt(jnp.clip(jnp.diag(cov), 0.0))
    dsc = jnp.sqrt(jnp.clip(jnp.sum(J**2, 0), 1e-300))
    uv, z = _project(R, C, f, cx, cy, data.led_world, data.mask)
    err = jnp.where(data.mask[:, None], uv - data.image_points, 0.0)
    n_valid = jnp.sum(data.mask)
    rms = jnp.sqrt(jnp.sum(err**2) / jnp.maximum(n_valid, 1))
    n_obs = 2 * n_valid + 2 * (data.imu_w > 0) + (data.focal_prior[1] > 0)
    finite = jnp.all(jnp.isfinite(p)) & jnp.isfinite(rms)
    # first-order optimality: cosine between the residual and every Jacobian column. Under vmap LM can
    # keep rejecting steps at the optimum until max_steps; such a frame is converged all the same.
    cosines = jnp.abs(J.T @ r) / (dsc * jnp.maximum(jnp.linalg.norm(r), 1e-300))
    converged = ok_lm | (jnp.max(cosines) < 1e-6) | (jnp.linalg.norm(r) < 1e-9)
    status = jnp.select(
        [(n_valid < 3) | (n_obs < config.n_params), ~finite, ~converged, jnp.any(data.mask & (z <= 0)), ~(cond < MAX_COND)],
        [Status.too_few_leds, Status.nonfinite, Status.not_converged, Status.behind_camera, Status.ill_conditioned],
        Status.ok,
    ).astype(jnp.int32)
    tvec = -R @ C
    return FrameSolution(
        position_m=C,
        rvec=so3_log(R),
        tvec=tvec,
        focal_px=f,
        cx=cx,
        cy=cy,
        cov=cov,
        sigma_position_m=sig[3:6],
        sigma_focal_px=sig[6] if config.estimate_focal else jnp.zeros(()),
        status=status,
        n_iter=jnp.asarray(n_steps, jnp.int32),
        rms_px=rms,
        cond=cond,
    )


# exported_jit: jax.jit whose traced program is kept on disk (occjax.compiled), so a new process
# skips the 3-8 s trace of the LM solver
@exported_jit(static_argnames=("config",), name="geometry.solve_frame")
def _solve_frame_jit(data, config):
    return _solve_one(data, config)


@exported_jit(static_argnames=("config",), name="geometry.solve_batch")
def _solve_batch_jit(data, config):
    return jax.vmap(lambda d: _solve_one(d, config))(data)


def make_frame_data(
    image_points,
    led_world,
    mask=None,
    *,
    focal_px=None,
    focal_prior=None,
    imu_rp=None,
    imu_sigma_rad=np.deg2rad(1.0),
    pixel_sigma=1.0,
    cx=0.0,
    cy=0.0,
    focal_init_px=None,
):
    """Build :class:`FrameData` (any leading batch shape) and the static ``estimate_focal`` flag.

    focal_px: known focal (fixes it) or None (estimated; init from ``focal_init_px``, the prior
    mean, the homography, or :data:`DEFAULT_FOCAL_PX`).
    """
    inputs = (image_points, led_world, mask, focal_px, focal_prior, imu_rp, imu_sigma_rad, pixel_sigma, cx, cy)
    # NumPy for concrete inputs (no eager JAX ops: each would compile a small program in a new
    # process); jax.numpy when traced (gradients through solve_frame)
    traced = any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(inputs))
    xp = jnp if traced else np
    ip = xp.asarray(image_points, xp.float64)
    if ip.shape[-1] != 2:
        raise ValueError(f"solve: image_points must be (..., N, 2) px, got shape {ip.shape}")
    lw = xp.asarray(led_world, xp.float64)
    if lw.shape[-1] != 3 or lw.shape[-2] != ip.shape[-2]:
        raise ValueError(f"solve: led_world must be (..., N, 3) with N = {ip.shape[-2]}, got {lw.shape}")
    batch = ip.shape[:-2]
    lw = xp.broadcast_to(lw, batch + lw.shape[-2:])
    m = xp.ones(ip.shape[:-1], bool) if mask is None else xp.broadcast_to(xp.asarray(mask, bool), ip.shape[:-1])
    m = m & xp.all(xp.isfinite(ip), -1) & xp.all(xp.isfinite(lw), -1)
    ip = xp.where(m[..., None], ip, 0.0)
    lw = xp.where(m[..., None], lw, 0.0)
    b = lambda x: xp.broadcast_to(xp.asarray(x, xp.float64), batch)
    estimate = focal_px is None
    if focal_prior is not None:
        mean, sigma = focal_prior
        prior = xp.stack([b(mean), 1.0 / b(sigma)], -1)
    else:
        prior = xp.zeros(batch + (2,))
    if estimate:
        guess = focal_init_px if focal_init_px is not None else (focal_prior[0] if focal_prior is not None else None)
        f = b(DEFAULT_FOCAL_PX if guess is None else guess)
        use_h = xp.broadcast_to(guess is None, batch)
    else:
        f = b(focal_px)
        use_h = xp.zeros(batch, bool)
    if imu_rp is not None:
        rp = xp.broadcast_to(xp.asarray(imu_rp, xp.float64), batch + (2,))
        imu_w = 1.0 / b(imu_sigma_rad)
    else:
        rp, imu_w = xp.zeros(batch + (2,)), b(0.0)
    data = FrameData(ip, lw, m, f, prior, rp, imu_w, b(pixel_sigma), b(cx), b(cy), use_h)
    return data, estimate


def solve_frame(
    image_points,
    led_world,
    mask=None,
    *,
    focal_px=None,
    focal_prior=None,
    imu_rp=None,
    imu_sigma_rad=np.deg2rad(1.0),
    pixel_sigma=1.0,
    cx=0.0,
    cy=0.0,
    robust=None,
    robust_scale_px=2.0,
    estimate_pp=False,
    focal_init_px=None,
    max_steps=100,
    method="lm",
) -> FrameSolution:
    """Solve one frame. image_points (N, 2) px, led_world (N, 3) m, mask (N,) bool.

    focal_px: known focal (px) or None to estimate it; focal_prior: (mean, sigma) px or None;
    imu_rp: gyroscope (roll, pitch) rad or None, with ``imu_sigma_rad``; pixel_sigma: px noise of
    the LED centres (scales the covariance); robust: None | "huber" | "cauchy".
    Differentiable (implicit adjoint) w.r.t. image_points, led_world, imu_rp, focal_px.
    """
    data, est = make_frame_data(
        image_points,
        led_world,
        mask,
        focal_px=focal_px,
        focal_prior=focal_prior,
        imu_rp=imu_rp,
        imu_sigma_rad=imu_sigma_rad,
        pixel_sigma=pixel_sigma,
        cx=cx,
        cy=cy,
        focal_init_px=focal_init_px,
    )
    if data.image_points.ndim != 2:
        raise ValueError("solve_frame: image_points must be (N, 2); use solve_batch for (B, N, 2)")
    config = SolveConfig(est, estimate_pp, robust, float(robust_scale_px), int(max_steps), method=method)
    return _solve_frame_jit(data, config)


def solve_batch(
    image_points,
    led_world,
    mask=None,
    *,
    focal_px=None,
    focal_prior=None,
    imu_rp=None,
    imu_sigma_rad=np.deg2rad(1.0),
    pixel_sigma=1.0,
    cx=0.0,
    cy=0.0,
    robust=None,
    robust_scale_px=2.0,
    estimate_pp=False,
    focal_init_px=None,
    max_steps=100,
    method="lm",
    first_pass_steps=None,
) -> FrameSolution:
    """``jit(vmap)`` of :func:`solve_frame` over frames: image_points (B, N, 2), led_world
    (B, N, 3) or (N, 3), mask (B, N); scalars or (B,) arrays for focal_px, cx, cy, pixel_sigma;
    imu_rp (B, 2). Pad missing LEDs with mask False. Returns a FrameSolution with leading B.

    method: "lm" (optimistix LevenbergMarquardt), "dogleg", "gn" or "fast" (:func:`marquardt`).
    first_pass_steps: if set, solve all frames with this step cap first, then re-solve only the
    frames that did not converge with ``max_steps`` (under vmap every frame pays for the slowest
    one, so a short first pass raises throughput)."""
    data, est = make_frame_data(
        image_points,
        led_world,
        mask,
        focal_px=focal_px,
        focal_prior=focal_prior,
        imu_rp=imu_rp,
        imu_sigma_rad=imu_sigma_rad,
        pixel_sigma=pixel_sigma,
        cx=cx,
        cy=cy,
        focal_init_px=focal_init_px,
    )
    if data.image_points.ndim != 3:
        raise ValueError(f"solve_batch: image_points must be (B, N, 2), got {data.image_points.shape}")
    config = SolveConfig(est, estimate_pp, robust, float(robust_scale_px), int(max_steps), method=method)
    if first_pass_steps is None:
        return _solve_batch_jit(data, config)
    sol = _solve_batch_jit(data, config._replace(max_steps=int(first_pass_steps)))
    idx = np.flatnonzero(np.asarray(sol.status) == Status.not_converged)
    if idx.size == 0:
        return sol
    n = bucket(idx.size, 1)  # bucketed size: few recompilations
    take = np.resize(idx, n)
    sub = _solve_batch_jit(jax.tree_util.tree_map(lambda x: x[take], data), config)
    return jax.tree_util.tree_map(lambda a, b: a.at[idx].set(b[: idx.size]), sol, sub)


def solve_from(data: FrameData, config: SolveConfig, R0, C0, f0) -> FrameSolution:  # noqa: D401
    """Solve one frame from a given start (R0 world->camera, C0 m, f0 px); for basin studies."""
    return _solve_one(data, config, R0, C0, f0)

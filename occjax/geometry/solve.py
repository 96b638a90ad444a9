"""Joint pose + focal-length solver of one frame: the residuals of :mod:`occjax.geometry.residual`
(LED reprojection through the camera model with its distortion, IMU roll/pitch, focal prior)
minimised over the pose and, optionally, the focal length and principal point.

Parametrisation: ``R_cw = exp([delta]) R0`` (local increment on the init rotation R0, NaN-safe
at 0); the LED centroid P0 sits at camera-frame ``t = Z (a, b, 1)`` with ``Z = Z_ref e^zeta``,
``f = f_ref e^(psi + zeta)`` and image offset ``m = f a`` (the near-degenerate f-depth direction
is then a straight line along ``zeta``); optional principal-point offsets
``(cx, cy) = (cx0, cy0) + f_ref (pu, pv)``. Robust losses (Huber, Cauchy; scale in pixels) rescale
each LED's whitened residual.

:class:`JointSolver` holds the static choices, the optimistix least-squares solver among them
(``optx.LevenbergMarquardt`` by default, or :class:`occjax.geometry.marquardt.Marquardt` for
throughput); ``solver.solve(obs, camera)`` solves one frame and ``solver.solve_batch`` a stack of
frames with ``jit(vmap)`` (padded LEDs: ``obs.mask``; a subset of LEDs: ``obs.with_mask``). Errors
are values: a :class:`occjax.geometry.status.Status` code per frame. The covariance is the Laplace
approximation ``(J^T J)^-1`` at the solution in physical parameters ``[delta (3) rad, position (3)
m, focal px, (cx px, cy px)]``. Gradients through the solve use optimistix's implicit adjoint; the
init is stop-gradiented. :func:`solve_frame` / :func:`solve_batch` take plain arrays.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from occjax.compiled import exported_jit
from occjax.geometry.camera import Camera, NoDistortion, pinhole, project_camera_points, undistort
from occjax.geometry.crlb import inverse_information
from occjax.geometry.marquardt import Marquardt, MarquardtState
from occjax.geometry.observations import Observations, array_module, make_observations
from occjax.geometry.padding import bucket
from occjax.geometry.pose_init import homography_init, similarity_init
from occjax.geometry.residual import camera_points, prior_residuals, reprojection_residuals
from occjax.geometry.rotation import so3_exp, so3_log
from occjax.geometry.status import Status, status_name

MAX_COND = 1e14
DEFAULT_FOCAL_PX = 1000.0
ROBUST = (None, "huber", "cauchy")


class JointSolver(eqx.Module):
    """Static solver choices (hashable: one compilation per distinct solver).

    solver: an optimistix least-squares solver. estimate_focal / estimate_pp: free focal length
    (fx = fy) / principal point. robust: None, "huber" or "cauchy" with ``robust_scale_px``.
    focal_init: "homography" (the homography's focal length when usable, else ``camera.fx``) or
    "given" (start from ``camera.fx``)."""

    solver: optx.AbstractLeastSquaresSolver = eqx.field(static=True, default=optx.LevenbergMarquardt(1e-8, 1e-8))
    estimate_focal: bool = eqx.field(static=True, default=True)
    estimate_pp: bool = eqx.field(static=True, default=False)
    robust: str | None = eqx.field(static=True, default=None)
    robust_scale_px: float = eqx.field(static=True, default=2.0)
    max_steps: int = eqx.field(static=True, default=100)
    focal_init: str = eqx.field(static=True, default="homography")

    def __check_init__(self):
        if self.robust not in ROBUST:
            raise ValueError(f"solve: robust must be None, 'huber' or 'cauchy', got {self.robust!r}")
        if self.focal_init not in ("homography", "given"):
            raise ValueError(f"solve: focal_init must be 'homography' or 'given', got {self.focal_init!r}")

    @property
    def n_params(self) -> int:
        return 6 + int(self.estimate_focal) + 2 * int(self.estimate_pp)

    def replace(self, **kw) -> JointSolver:
        return dataclasses.replace(self, **kw)

    def solve(self, obs: Observations, camera: Camera) -> FrameSolution:
        """One frame (no batch dims). ``camera.intrinsics.fx`` is the known focal length, or the
        start when it is estimated."""
        return _solve_frame_jit(obs, camera, self)

    def solve_batch(self, obs: Observations, camera: Camera, first_pass_steps: int | None = None) -> FrameSolution:
        """``jit(vmap)`` over a leading batch axis B of ``obs`` and ``camera`` (every leaf (B, ...)).

        first_pass_steps: solve all frames with this step cap first, then re-solve only the frames
        that did not converge with ``max_steps`` (under vmap every frame pays for the slowest one,
        so a short first pass raises throughput)."""
        if first_pass_steps is None:
            return _solve_batch_jit(obs, camera, self)
        sol = _solve_batch_jit(obs, camera, self.replace(max_steps=int(first_pass_steps)))
        idx = np.flatnonzero(np.asarray(sol.status) == Status.not_converged)
        if idx.size == 0:
            return sol
        take = np.resize(idx, bucket(idx.size, 1))  # bucketed size: few recompilations
        sub_obs, sub_cam = jax.tree_util.tree_map(lambda x: x[take], (obs, camera))
        sub = _solve_batch_jit(sub_obs, sub_cam, self)
        return jax.tree_util.tree_map(lambda a, b: a.at[idx].set(b[: idx.size]), sol, sub)

    def solve_from(self, obs: Observations, camera: Camera, R0, C0, f0) -> FrameSolution:
        """One frame from a given start (R0 world->camera, C0 m, f0 px); for basin studies (vmappable)."""
        return _solve_one(obs, camera, self, R0, C0, f0)


class FrameSolution(eqx.Module):
    """Per-frame result (leading batch dim B from ``solve_batch``)."""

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
    n_iter: jnp.ndarray  # int32 solver steps
    rms_px: jnp.ndarray  # () RMS reprojection error over valid LEDs
    cond: jnp.ndarray  # () condition number of J^T J (column-scaled)

    @property
    def status_str(self):
        return status_name(self.status)


# ---------------------------------------------------------------- model


class _Chart(eqx.Module):
    """What maps parameters p to a pose and camera: the frame, R0 and the scales of the chart."""

    obs: Observations
    camera: Camera
    R0: jnp.ndarray
    f_ref: jnp.ndarray
    P0: jnp.ndarray
    Z_ref: jnp.ndarray


def _unpack(p, chart: _Chart, js: JointSolver):
    """Parameters p = [delta (3), m (2), zeta, (psi), (pu, pv)] -> (R_cw, C, camera)."""
    R = so3_exp(p[:3]) @ chart.R0
    Z = chart.Z_ref * jnp.exp(p[5])
    k = 6
    if js.estimate_focal:
        f = chart.f_ref * jnp.exp(p[k] + p[5])
        k += 1
    else:
        f = chart.camera.intrinsics.fx
    ab = p[3:5] * chart.f_ref / f
    t = Z * jnp.concatenate([ab, jnp.ones(1)])
    C = chart.P0 - R.T @ t
    cam = chart.camera.with_focal(f)
    if js.estimate_pp:
        cx = chart.camera.intrinsics.cx + chart.f_ref * p[k]
        cy = chart.camera.intrinsics.cy + chart.f_ref * p[k + 1]
        cam = eqx.tree_at(lambda c: (c.intrinsics.cx, c.intrinsics.cy), cam, (cx, cy))
    return R, C, cam


def physical(p, chart: _Chart, js: JointSolver):
    """[delta (3) rad, position (3) m, (focal px), (cx, cy px)] of parameters p (same length)."""
    R, C, cam = _unpack(p, chart, js)
    out = [p[:3], C]
    if js.estimate_focal:
        out.append(cam.intrinsics.fx[None])
    if js.estimate_pp:
        out.append(jnp.stack([cam.intrinsics.cx, cam.intrinsics.cy]))
    return jnp.concatenate(out)


def setup(obs: Observations, camera: Camera, js: JointSolver, R0, C0, f0):
    """The chart and the start p0 for an initial pose (R0 world->camera, C0 m, f0 px)."""
    f_ref = f0 if js.estimate_focal else camera.intrinsics.fx
    w = obs.mask.astype(jnp.float64)
    P0 = jnp.sum(obs.leds_m * w[:, None], 0) / jnp.maximum(jnp.sum(w), 1.0)
    t0 = R0 @ (P0 - C0)
    Z_ref = jnp.where(t0[2] > 1e-6, t0[2], jnp.maximum(jnp.abs(t0[2]), 1e-3))
    ab0 = t0[:2] / Z_ref
    p0 = jnp.concatenate([jnp.zeros(3), ab0, jnp.zeros(js.n_params - 5)])
    return _Chart(obs, camera, R0, f_ref, P0, Z_ref), p0


def _robust_scale(e, js: JointSolver, obs: Observations):
    """Per-point factor sqrt(rho(s) / s), s = |e|^2 (whitened), so sum(scaled^2) = sum rho."""
    if js.robust is None:
        return jnp.ones(e.shape[0])
    sigma = jnp.sqrt(0.5 * (obs.cov_px[:, 0, 0] + obs.cov_px[:, 1, 1]))  # px, per LED
    k = js.robust_scale_px / sigma
    s = jnp.sum(e * e, -1)
    ss = jnp.where(s > 1e-12, s, 1.0)
    if js.robust == "huber":
        rho = jnp.where(ss <= k * k, ss, 2.0 * k * jnp.sqrt(ss) - k * k)
    else:
        rho = k * k * jnp.log1p(ss / (k * k))
    return jnp.where(s > 1e-12, jnp.sqrt(rho / ss), 1.0)


def residuals(p, chart: _Chart, js: JointSolver):
    """Whitened residual vector (2N + 3,) for parameters ``p`` (k,)."""
    R, C, cam = _unpack(p, chart, js)
    e, _ = reprojection_residuals(R, C, cam, chart.obs)
    e = e * _robust_scale(e, js, chart.obs)[:, None]
    return jnp.concatenate([e.ravel(), prior_residuals(R, cam, chart.obs)])


# ---------------------------------------------------------------- init


def initial_guess(obs: Observations, camera: Camera, js: JointSolver):
    """Closed-form init on the undistorted LED centres: homography (>= 4 LEDs) or tilt-compensated
    similarity, the lower reprojection cost wins. Returns (R0 (3, 3), C0 (3,), f0 ())."""
    obs, camera = jax.tree_util.tree_map(jax.lax.stop_gradient, (obs, camera))
    ip = jnp.where(obs.mask[:, None], undistort(obs.uv_px, camera), 0.0)
    f, cx, cy = camera.intrinsics.fx, camera.intrinsics.cx, camera.intrinsics.cy
    has_imu = obs.imu_weight > 0
    roll = jnp.where(has_imu, obs.imu_rp_rad[0], 0.0)
    pitch = jnp.where(has_imu, obs.imu_rp_rad[1], 0.0)
    Rh, Ch, fh, okh = homography_init(ip, obs.leds_m, obs.mask, f, cx, cy, js.estimate_focal)
    if js.focal_init != "homography":
        fh = f
    Rs, Cs, fs, oks = similarity_init(ip, obs.leds_m, obs.mask, f, cx, cy, roll, pitch)
    pin = obs  # the init's cost: pinhole model on the undistorted points
    pin = eqx.tree_at(lambda o: o.uv_px, pin, ip)

    def cost(R, C, f):
        Xc = camera_points(R, C, pin)
        uv = project_camera_points(Xc, pinhole(f, cx, cy))
        e = jnp.where(pin.mask[:, None], uv - pin.uv_px, 0.0)
        c = jnp.sum(e * e) + 1e12 * jnp.sum(pin.mask & (Xc[:, 2] <= 0))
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


def _solve_one(obs: Observations, camera: Camera, js: JointSolver, R0=None, C0=None, f0=None) -> FrameSolution:
    if R0 is None:
        R0, C0, f0 = initial_guess(obs, camera, js)
    chart, p0 = setup(obs, camera, js, R0, C0, f0)
    fn = lambda p, a: residuals(p, a, js)
    sol = optx.least_squares(fn, js.solver, p0, args=chart, max_steps=js.max_steps, throw=False)
    p, n_steps, ok_lm = sol.value, sol.stats["num_steps"], sol.result == optx.RESULTS.successful
    if isinstance(sol.state, MarquardtState):  # residual and Jacobian at p are in the state
        r, J = sol.state.residual, sol.state.jac
    else:
        r, J = fn(p, chart), jax.jacfwd(fn)(p, chart)
    R, C, cam = _unpack(p, chart, js)
    # Laplace covariance: (J^T J)^-1 in p, mapped to physical parameters by G = d phys / d p
    G = jax.jacfwd(physical)(p, chart, js)
    Jphys = jnp.linalg.solve(G.T, J.T).T  # d r / d phys
    cov, cond = inverse_information(Jphys)
    sig = jnp.sqrt(jnp.clip(jnp.diag(cov), 0.0))
    Xc = camera_points(R, C, obs)
    z = Xc[:, 2]
    err = jnp.where(obs.mask[:, None], project_camera_points(Xc, cam) - obs.uv_px, 0.0)
    n_valid = jnp.sum(obs.mask)
    rms = jnp.sqrt(jnp.sum(err**2) / jnp.maximum(n_valid, 1))
    n_obs = 2 * n_valid + 2 * (obs.imu_weight > 0) + (obs.focal_weight > 0)
    finite = jnp.all(jnp.isfinite(p)) & jnp.isfinite(rms)
    # first-order optimality: cosine between the residual and every Jacobian column. Under vmap LM can
    # keep rejecting steps at the optimum until max_steps; such a frame is converged all the same.
    dsc = jnp.sqrt(jnp.clip(jnp.sum(J**2, 0), 1e-300))
    cosines = jnp.abs(J.T @ r) / (dsc * jnp.maximum(jnp.linalg.norm(r), 1e-300))
    converged = ok_lm | (jnp.max(cosines) < 1e-6) | (jnp.linalg.norm(r) < 1e-9)
    status = jnp.select(
        [(n_valid < 3) | (n_obs < js.n_params), ~finite, ~converged, jnp.any(obs.mask & (z <= 0)), ~(cond < MAX_COND)],
        [Status.too_few_leds, Status.nonfinite, Status.not_converged, Status.behind_camera, Status.ill_conditioned],
        Status.ok,
    ).astype(jnp.int32)
    return FrameSolution(
        position_m=C,
        rvec=so3_log(R),
        tvec=-R @ C,
        focal_px=cam.intrinsics.fx,
        cx=cam.intrinsics.cx,
        cy=cam.intrinsics.cy,
        cov=cov,
        sigma_position_m=sig[3:6],
        sigma_focal_px=sig[6] if js.estimate_focal else jnp.zeros(()),
        status=status,
        n_iter=jnp.asarray(n_steps, jnp.int32),
        rms_px=rms,
        cond=cond,
    )


# exported_jit: jax.jit whose traced program is kept on disk (occjax.compiled), so a new process
# skips the 3-8 s trace of the LM solver
@exported_jit(static_argnames=("js",), name="geometry.solve_frame")
def _solve_frame_jit(obs, camera, js):
    return _solve_one(obs, camera, js)


@exported_jit(static_argnames=("js",), name="geometry.solve_batch")
def _solve_batch_jit(obs, camera, js):
    return jax.vmap(lambda o, c: _solve_one(o, c, js))(obs, camera)


# ---------------------------------------------------------------- plain-array interface


def _principal_point(cx, cy):
    """cx, cy, or (0, 0) with a warning when they were not given (a silent image-corner principal
    point biases every pose: the solvers do not know the image size)."""
    if cx is None or cy is None:
        import warnings

        warnings.warn(
            "solve: cx, cy not given: the principal point is taken as (0, 0), the image corner; pass the image "
            "centre ((width - 1) / 2, (height - 1) / 2) or a calibrated principal point",
            stacklevel=4,
        )
    return (0.0 if cx is None else cx), (0.0 if cy is None else cy)


def problem(
    image_points,
    led_world,
    mask=None,
    *,
    focal_px=None,
    focal_prior=None,
    imu_rp=None,
    imu_sigma_rad=np.deg2rad(1.0),
    pixel_sigma=1.0,
    pixel_cov=None,
    cx=None,
    cy=None,
    distortion=None,
    focal_init_px=None,
    **solver_options,
) -> tuple[Observations, Camera, JointSolver]:
    """Observations, camera (leaves broadcast to the batch shape of ``image_points``) and solver
    from plain arrays; the arguments of :func:`solve_frame`. cx, cy: give the principal point
    (the image centre ((w - 1) / 2, (h - 1) / 2) when nothing better is known): without it the
    solvers use (0, 0), the image corner, and warn."""
    cx, cy = _principal_point(cx, cy)
    # NumPy for concrete inputs (no eager JAX ops, each a small compilation in a new process)
    xp = array_module(image_points, led_world, mask, focal_px, focal_prior, imu_rp, pixel_sigma, cx, cy)
    ip = xp.asarray(image_points, xp.float64)
    ps = xp.asarray(pixel_sigma, xp.float64)
    if ps.ndim and ps.shape == ip.shape[:-2]:  # one sigma per frame
        ps = ps[..., None]
    obs = make_observations(
        ip,
        led_world,
        mask,
        sigma_px=ps,
        cov_px=pixel_cov,
        imu_rp_rad=imu_rp,
        imu_sigma_rad=imu_sigma_rad if imu_rp is not None else None,
        focal_prior=focal_prior,
    )
    batch = obs.uv_px.shape[:-2]
    estimate = focal_px is None
    if estimate:
        guess = focal_init_px if focal_init_px is not None else (focal_prior[0] if focal_prior is not None else None)
        f = DEFAULT_FOCAL_PX if guess is None else guess
        focal_init = "homography" if guess is None else "given"
    else:
        f, focal_init = focal_px, "given"
    cam = pinhole(f, cx, cy, distortion=NoDistortion() if distortion is None else distortion)
    cam = jax.tree_util.tree_map(lambda x: xp.broadcast_to(xp.asarray(x, xp.float64), batch), cam)
    return obs, cam, JointSolver(estimate_focal=estimate, focal_init=focal_init, **solver_options)


def solve_frame(image_points, led_world, mask=None, **kw) -> FrameSolution:
    """Solve one frame. image_points (N, 2) px, led_world (N, 3) m, mask (N,) bool.

    focal_px: known focal (px) or None to estimate it (start: ``focal_init_px``, the prior mean, the
    homography, or :data:`DEFAULT_FOCAL_PX`); focal_prior: (mean, sigma) px or None; imu_rp:
    gyroscope (roll, pitch) rad or None, with ``imu_sigma_rad``; pixel_sigma: px noise of the LED
    centres (scalar, (N,) or (N, 2)), or ``pixel_cov`` (N, 2, 2) px^2 per-LED covariances (the
    decoder's) in its place; cx, cy: principal point; distortion: the lens
    (:mod:`occjax.geometry.camera`, known); and the :class:`JointSolver` fields (solver, robust,
    robust_scale_px, estimate_pp, max_steps). Differentiable (implicit adjoint) w.r.t.
    image_points, led_world, imu_rp, focal_px.
    """
    obs, cam, js = problem(image_points, led_world, mask, **kw)
    if obs.uv_px.ndim != 2:
        raise ValueError("solve_frame: image_points must be (N, 2); use solve_batch for (B, N, 2)")
    return js.solve(obs, cam)


def solve_batch(image_points, led_world, mask=None, *, first_pass_steps=None, **kw) -> FrameSolution:
    """:func:`solve_frame` over frames with ``jit(vmap)``: image_points (B, N, 2), led_world
    (B, N, 3) or (N, 3), mask (B, N); scalars or (B,) arrays for focal_px, cx, cy, pixel_sigma;
    imu_rp (B, 2). Pad missing LEDs with mask False. ``first_pass_steps``: see
    :meth:`JointSolver.solve_batch`. Returns a FrameSolution with leading B."""
    obs, cam, js = problem(image_points, led_world, mask, **kw)
    if obs.uv_px.ndim != 3:
        raise ValueError(f"solve_batch: image_points must be (B, N, 2), got {obs.uv_px.shape}")
    return js.solve_batch(obs, cam, first_pass_steps)


__all__ = ["FrameSolution", "JointSolver", "Marquardt", "initial_guess", "problem", "solve_batch", "solve_frame"]

"""The recording-level model: every frame's pose, estimated together with what the frames share.

Unknowns: per frame ``i`` a pose ``x_i = (delta_i, C_i)`` (``R_i = exp([delta_i]) R0_i``
world->camera, camera centre C_i m, at the frame's start time); shared by the recording
``theta = (b_roll, b_pitch, b_yaw, log f / f_ref)``: the IMU's constant attitude offsets (rad; a
real phone's gravity estimate and IMU-to-camera mounting are off by a constant) and the focal
length (when it is not known). Fixed parameters have zero Jacobian columns (``free``).

Whitened residuals (so ``0.5 |r|^2`` is the negative log-posterior up to constants):

- LED j of frame i, imaged at the pose of its own time (:mod:`occjax.geometry.rolling_shutter`;
  the pose is interpolated towards the neighbouring frame ``n(i)``):
  ``c L_ij^-1 (pi(R(tau_ij), C(tau_ij), L_j; f) - u_ij)`` with ``cov_ij = L_ij L_ij^T`` the
  decoder's centre covariance and ``c = 1 / sigma_0`` a variance factor of the recording;
- IMU of frame i: ``wrap(roll_i + b_roll - roll_imu) / sigma_rp`` (pitch the same),
  ``wrap(yaw_i + b_yaw - yaw_imu) / sigma_yaw`` when the IMU gives yaw;
- priors on theta: ``b / sigma_b`` (a phone's attitude offsets: :data:`BIAS_PRIOR_RAD`) and the
  calibration's focal prior ``(f - mean) / sigma``.

The noise levels ``sigma_rp``, ``sigma_yaw`` and ``sigma_0^2`` are variance components,
estimated by Foerstner's iteration (the REML estimate at its fixed point): for each group g of
residuals, ``sigma_g^2 <- (sigma_g^2 |r_g|^2 + nu0 s0_g^2) / (rho_g + nu0)``, ``rho_g`` the
group's redundancy (``sum (1 - h_jj)`` over its rows, h the hat matrix of the whole recording),
with a weak prior (``nu0`` = :data:`PRIOR_DOF` pseudo-observations at a typical phone's level
``s0_g``) so that a group without redundancy keeps the typical level instead of collapsing.

The normal equations are block-tridiagonal in the poses (a frame couples to its interpolation
neighbour) with an arrow for theta, solved by :mod:`occjax.geometry.block_tridiagonal` inside a
Levenberg-Marquardt loop (``lax.while_loop``, per-frame Jacobians by ``vmap(jacfwd)``); the
covariance of each frame's pose is marginal over theta and the neighbours. Derivation, tests and
measured numbers: docs/recording-model.md.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from occjax import compiled
from occjax.compiled import exported_jit
from occjax.geometry import block_tridiagonal as bt
from occjax.geometry import smooth_prior as sm
from occjax.geometry.camera import NoDistortion, RadialTangential
from occjax.geometry.check import MAX_VARIANCE_FACTOR
from occjax.geometry.padding import bucket, pad_axis0, recording_bucket
from occjax.geometry.rolling_shutter import line_axis, neighbours, pose_at, project_at
from occjax.geometry.rotation import R_wc_to_attitude, R_wc_to_attitude_np, so3_exp, so3_exp_np, so3_log_np
from occjax.geometry.status import Status

P = 6  # pose parameters per frame
K = 4  # shared: roll, pitch, yaw offsets (rad), log focal
DEG = np.pi / 180.0
BIAS_PRIOR_RAD = np.array([2.0, 2.0, 30.0]) * DEG
"""Prior sigma of the IMU's roll, pitch and yaw offsets: phone accelerometers' tilt is within
~1-2 deg of the camera's (mounting, calibration); an indoor magnetometer's heading can be tens of
degrees off (steel, wiring)."""
TYPICAL_SIGMA_RAD = np.array([0.5, 2.0]) * DEG
"""Typical phone IMU noise (roll/pitch, yaw): the variance components' prior level ``s0``."""
PRIOR_DOF = 2.0
"""Weight of that prior, in pseudo-observations (the data outweigh it from a few frames on)."""
MAX_COND = 1e14
MAX_COND_DROP = 1e10
"""An LED is rejected only if its frame's own information without it stays below this condition
(correlation-scaled): 3-LED frames are ~1e6, a near-collinear triple 1e10-1e16; computed by
subtracting the LED's rows, it is reliable to ~1e12, and 1e10 keeps the frame numerically
determined."""
Z_MIN = 1e-6


class Data(NamedTuple):
    """A padded recording (leading F frames, N LED slots), all arrays.

    uv (F, N, 2) px; Linv (F, N, 2, 2) inverse Cholesky factors of the centre covariances; leds
    (F, N, 3) m; radius (F, N) m (the LED discs: the model predicts their outline centres); mask (F, N); tau (F, N) s after the frame start; s_pos, s_rot (F, N) interpolation
    fractions towards the neighbour nb (F,) int; omega (F, 3) rad/s gyroscope (0 without); imu
    (F, 3) roll, pitch, yaw rad; imu_rp, imu_yaw (F,) bool; R0 (F, 3, 3) reference rotations;
    anchor (F,) bool (frames that take no part: held at their start); cx, cy, f_ref () px;
    focal_prior (2,) (mean px, 1/sigma; 0: none); bias_w (3,) 1/sigma of the offsets' prior;
    free (K,) 1.0 where theta is estimated; dist (5,) the lens, OpenCV's (k1, k2, p1, p2, k3),
    or (0,): pinhole; axis (2,) the image axis along which the read-out lines are stacked
    (:func:`~occjax.geometry.rolling_shutter.line_axis`: the decoder samples each outline on the
    lines, which through a lens moves the fitted centre); cv_dt (F,) s from frame i to frame i + 1
    where the constant-velocity prior links them (0: no link; only with the smoothed state,
    :mod:`occjax.geometry.smooth_prior`), cv_w (12,) its 1 / sqrt(q) of position (m^2 / s^3) and
    rotation (rad^2 / s^3) per axis, :data:`occjax.geometry.smooth_prior.GROUPS`."""

    uv: jnp.ndarray
    Linv: jnp.ndarray
    leds: jnp.ndarray
    radius: jnp.ndarray
    mask: jnp.ndarray
    tau: jnp.ndarray
    s_pos: jnp.ndarray
    s_rot: jnp.ndarray
    nb: jnp.ndarray
    omega: jnp.ndarray
    imu: jnp.ndarray
    imu_rp: jnp.ndarray
    imu_yaw: jnp.ndarray
    R0: jnp.ndarray
    anchor: jnp.ndarray
    cx: jnp.ndarray
    cy: jnp.ndarray
    f_ref: jnp.ndarray
    focal_prior: jnp.ndarray
    bias_w: jnp.ndarray
    free: jnp.ndarray
    dist: jnp.ndarray
    axis: jnp.ndarray
    cv_dt: jnp.ndarray
    cv_w: jnp.ndarray


class Weights(NamedTuple):
    """1 / sigma of the variance components: pixel factor (1 / sigma_0), IMU roll/pitch, IMU yaw."""

    pix: jnp.ndarray
    rp: jnp.ndarray
    yaw: jnp.ndarray


def _wrap(a):
    return jnp.arctan2(jnp.sin(a), jnp.cos(a))


def lens(dist):
    """The lens of distortion coefficients (5,) (OpenCV order) as a camera-model distortion; (0,):
    none (a static shape, so a pinhole recording compiles without the lens' terms)."""
    if dist.shape[-1] == 0:
        return NoDistortion()
    return RadialTangential(*(dist[k] for k in range(5)))


def frame_pose(x, R0):
    """(R world->camera, C) of pose parameters x (6,) (or a smoothed state (12,)) on the reference
    rotation R0."""
    return so3_exp(x[:3]) @ R0, x[3:6]


def led_poses(x_i, x_n, d, R0_n):
    """Poses (R (N, 3, 3), C (N, 3)) at frame i's LED times; d is frame i's slice of :class:`Data`.
    A smoothed state (12,) moves with its own velocities (:func:`occjax.geometry.smooth_prior.pose_at_time`)."""
    if x_i.shape[0] == sm.SP:
        return sm.pose_at_time(x_i, d.R0, d.tau)
    R_i, C_i = frame_pose(x_i, d.R0)
    R_n, C_n = frame_pose(x_n, R0_n)
    return pose_at(R_i, C_i, R_n, C_n, d.s_pos, d.s_rot, d.tau, d.omega)


def frame_residuals(x_i, x_n, theta, d, R0_n, w: Weights):
    """Whitened residuals (2N + 3,) of one frame: LEDs (row-major), IMU roll, pitch, yaw; with a
    smoothed state (x (12,)) also the constant-velocity prior to the next frame (12 rows,
    :func:`occjax.geometry.smooth_prior.cv_residuals`)."""
    R, C = led_poses(x_i, x_n, d, R0_n)
    f = d.f_ref * jnp.exp(theta[3])
    uv, _ = project_at(R, C, d.leds, f, d.cx, d.cy, d.radius, lens(d.dist), axis=d.axis)
    e = jnp.einsum("nij,nj->ni", d.Linv, uv - d.uv) * w.pix
    e = jnp.where(d.mask[:, None], e, 0.0)
    R_i, _ = frame_pose(x_i, d.R0)
    roll, pitch, yaw = R_wc_to_attitude(R_i.T)
    rp = _wrap(jnp.stack([roll + theta[0], pitch + theta[1]]) - d.imu[:2]) * w.rp
    y = _wrap(yaw + theta[2] - d.imu[2]) * w.yaw
    out = [e.ravel(), jnp.where(d.imu_rp, rp, 0.0), jnp.where(d.imu_yaw, y, 0.0)[None]]
    if x_i.shape[0] == sm.SP:
        out.append(sm.cv_residuals(x_i, x_n, d.R0, R0_n, d.cv_dt, d.cv_w))
    return jnp.concatenate(out)


def shared_residuals(theta, data: Data):
    """Priors on theta (4,): the offsets' prior (3) and the focal prior (1)."""
    b = theta[:3] * data.bias_w * data.free[:3]
    f = data.f_ref * jnp.exp(theta[3])
    fp = (f - data.focal_prior[0]) * data.focal_prior[1] * data.free[3]
    return jnp.concatenate([b, fp[None]])


def _frame_fields(data):
    keys = ("uv", "Linv", "leds", "radius", "mask", "tau", "s_pos", "s_rot", "omega", "imu", "imu_rp", "imu_yaw", "R0", "cv_dt")
    return {k: getattr(data, k) for k in keys}


class _Frame(NamedTuple):
    uv: jnp.ndarray
    Linv: jnp.ndarray
    leds: jnp.ndarray
    radius: jnp.ndarray
    mask: jnp.ndarray
    tau: jnp.ndarray
    s_pos: jnp.ndarray
    s_rot: jnp.ndarray
    omega: jnp.ndarray
    imu: jnp.ndarray
    imu_rp: jnp.ndarray
    imu_yaw: jnp.ndarray
    R0: jnp.ndarray
    cv_dt: jnp.ndarray
    cx: jnp.ndarray
    cy: jnp.ndarray
    f_ref: jnp.ndarray
    dist: jnp.ndarray
    axis: jnp.ndarray
    cv_w: jnp.ndarray


def _frames(data: Data) -> _Frame:
    F = data.uv.shape[0]
    bc = lambda a: jnp.broadcast_to(a, (F,))
    return _Frame(
        **_frame_fields(data), cx=bc(data.cx), cy=bc(data.cy), f_ref=bc(data.f_ref),
        dist=jnp.broadcast_to(data.dist, (F,) + data.dist.shape), axis=jnp.broadcast_to(data.axis, (F, 2)),
        cv_w=jnp.broadcast_to(data.cv_w, (F,) + data.cv_w.shape),
    )  # fmt: skip


def all_residuals(X, theta, data: Data, w: Weights):
    """(F, 2N + 3) per-frame residuals and the (4,) shared ones."""
    fr = _frames(data)
    r = jax.vmap(frame_residuals, in_axes=(0, 0, None, 0, 0, None))(X, X[data.nb], theta, fr, data.R0[data.nb], w)
    return r, shared_residuals(theta, data)


# the motion models' comparison (:func:`_common_chi2`) evaluates the residuals once per model: as
# an exported program, not op by op (eager, that was ~6 s of a warm `occjax demo`)
residuals_program = exported_jit(name="geometry.recording.all_residuals", fast_compile=True)(all_residuals)


def cost(X, theta, data, w):
    r, rs = all_residuals(X, theta, data, w)
    return jnp.sum(r * r) + jnp.sum(rs * rs)


class Blocks(NamedTuple):
    D: jnp.ndarray  # (F, P, P)
    B: jnp.ndarray  # (F, P, P) block (i, i + 1)
    W: jnp.ndarray  # (F, P, K)
    V: jnp.ndarray  # (K, K)
    gx: jnp.ndarray  # (F, P)
    gt: jnp.ndarray  # (K,)
    r: jnp.ndarray  # (F, M)
    J: jnp.ndarray  # (F, M, 2P + K) per-frame Jacobian [x_i, x_n, theta]
    cost: jnp.ndarray


def normal_equations(X, theta, data: Data, w: Weights) -> Blocks:
    """J^T J and J^T r of the whole recording in blocks (see :mod:`occjax.geometry.block_tridiagonal`)."""
    fr = _frames(data)
    F, P = X.shape  # P: 6 (pose), or 12 (a smoothed state)

    def one(x_i, x_n, d, R0_n):
        z = jnp.concatenate([x_i, x_n, theta])
        fn = lambda z: frame_residuals(z[:P], z[P : 2 * P], z[2 * P :], d, R0_n, w)
        return fn(z), jax.jacfwd(fn)(z)

    r, J = jax.vmap(one)(X, X[data.nb], fr, data.R0[data.nb])
    J = J.at[..., 2 * P :].multiply(data.free)
    Ji, Jn, Jt = J[..., :P], J[..., P : 2 * P], J[..., 2 * P :]
    nb = data.nb
    idx = jnp.arange(F)
    D = jnp.einsum("fmi,fmj->fij", Ji, Ji)
    D = D.at[nb].add(jnp.einsum("fmi,fmj->fij", Jn, Jn))
    cross = jnp.einsum("fmi,fmj->fij", Ji, Jn)  # block (i, nb(i))
    fwd = nb == idx + 1
    bwd = nb == idx - 1
    B = jnp.zeros((F, P, P)).at[idx].add(jnp.where(fwd[:, None, None], cross, 0.0))
    B = B.at[jnp.maximum(idx - 1, 0)].add(jnp.where(bwd[:, None, None], jnp.swapaxes(cross, 1, 2), 0.0))
    W = jnp.einsum("fmi,fmk->fik", Ji, Jt)
    W = W.at[nb].add(jnp.einsum("fmi,fmk->fik", Jn, Jt))
    gx = jnp.einsum("fmi,fm->fi", Ji, r)
    gx = gx.at[nb].add(jnp.einsum("fmi,fm->fi", Jn, r))
    rs = shared_residuals(theta, data)
    Js = jax.jacfwd(shared_residuals)(theta, data) * data.free
    V = jnp.einsum("fmk,fml->kl", Jt, Jt) + Js.T @ Js
    gt = jnp.einsum("fmk,fm->k", Jt, r) + Js.T @ rs
    anchor = data.anchor[:, None, None] * jnp.eye(P)
    D = D + anchor + 1e-9 * jnp.eye(P)
    V = V + jnp.diag(1.0 - data.free)
    return Blocks(D, B, W, V, gx, gt, r, J, jnp.sum(r * r) + jnp.sum(rs * rs))


class LMState(NamedTuple):
    X: jnp.ndarray
    theta: jnp.ndarray
    cost: jnp.ndarray
    lam: jnp.ndarray
    it: jnp.ndarray
    done: jnp.ndarray
    converged: jnp.ndarray


# exported_jit: traced once per machine, not per process (occjax.compiled)
@exported_jit(static_argnames=("max_iter",), name="geometry.recording.levenberg_marquardt")
def levenberg_marquardt(X0, theta0, data: Data, w: Weights, max_iter: int = 400) -> LMState:
    """Minimise the recording's cost over (X (F, 6), theta (K,)) from (X0, theta0)."""

    def body(s: LMState):
        b = normal_equations(s.X, s.theta, data, w)
        eyeP, eyeK = jnp.eye(s.X.shape[1]), jnp.eye(K)
        D = b.D + s.lam * b.D * eyeP
        V = b.V + s.lam * b.V * eyeK
        sol = bt.solve_arrow(D, b.B, b.W, V, -b.gx, -b.gt)
        dx = jnp.where(data.anchor[:, None], 0.0, sol.dx)
        X_new = s.X + dx
        th_new = s.theta + sol.dtheta * data.free
        c_new = cost(X_new, th_new, data, w)
        acc = jnp.isfinite(c_new) & (c_new <= b.cost)
        rel = (b.cost - c_new) / jnp.maximum(b.cost, 1e-300)
        step = jnp.max(jnp.abs(dx)) + jnp.max(jnp.abs(sol.dtheta))
        # a near-Gauss-Newton step (small lam) that changes chi2 by < 1e-6 leaves < 1e-6 to gain:
        # converged, however slowly a flat valley (focal vs depth on near-level frames) is crossed,
        # and also when rounding makes that step raise chi2 by as little (at the minimum; it was
        # rejected, the damping raised to 1e9 and the fit reported not converged)
        gn_done = (s.lam < 1e-2) & (jnp.abs(b.cost - c_new) < 1e-6)
        conv = (acc & ((rel < 1e-12) | (step < 1e-11))) | gn_done
        lam = jnp.clip(jnp.where(acc, s.lam * 0.2, s.lam * 5.0), 1e-9, 1e9)
        return LMState(
            jnp.where(acc, X_new, s.X),
            jnp.where(acc, th_new, s.theta),
            jnp.where(acc, c_new, b.cost),
            lam,
            s.it + 1,
            conv | (s.lam >= 1e9),
            conv,
        )

    c0 = cost(X0, theta0, data, w)
    s0 = LMState(X0, theta0, c0, jnp.asarray(1e-4), jnp.asarray(0), jnp.asarray(False), jnp.asarray(False))
    return jax.lax.while_loop(lambda s: (s.it < max_iter) & ~s.done, body, s0)


class Stats(NamedTuple):
    """At a solution: covariances (whitened model), redundancies and residual sums per group."""

    cov_x: jnp.ndarray  # (F, P, P)
    cov_theta: jnp.ndarray  # (K, K)
    cov_x_theta: jnp.ndarray  # (F, P, K)
    r: jnp.ndarray  # (F, M)
    h: jnp.ndarray  # (F, M) hat-matrix diagonal
    led_stat: jnp.ndarray  # (F, N) each LED's w-test statistic r_b^T (I - H)_bb^-1 r_b (chi-square 2 dof)
    cond: jnp.ndarray  # (F,) condition of each frame's conditional information (correlation-scaled)
    cond_theta: jnp.ndarray  # ()
    cost: jnp.ndarray
    cond_own: jnp.ndarray  # (F,) condition of each frame's own information (its rows, its pose)
    cond_drop: jnp.ndarray  # (F, N) the same with LED n's rows left out


@exported_jit(name="geometry.recording.statistics")
def statistics(X, theta, data: Data, w: Weights) -> Stats:
    """Covariances and hat-matrix diagonal of the recording at (X, theta)."""
    b = normal_equations(X, theta, data, w)
    sol = bt.solve_arrow(b.D, b.B, b.W, b.V, jnp.zeros_like(b.gx), jnp.zeros_like(b.gt))
    cov = bt.marginal_covariance(sol)
    F, P = X.shape
    idx = jnp.arange(F)
    nb = data.nb
    # cov(x_i, x_nb(i)): the next frame's cross block, or the previous one's transposed
    prev = jnp.swapaxes(cov.x_next[jnp.maximum(idx - 1, 0)], 1, 2)
    c_in = jnp.where((nb == idx + 1)[:, None, None], cov.x_next, jnp.where((nb == idx - 1)[:, None, None], prev, 0.0))
    top = jnp.concatenate([cov.x, c_in, cov.x_theta], -1)
    mid = jnp.concatenate([jnp.swapaxes(c_in, 1, 2), cov.x[nb], cov.x_theta[nb]], -1)
    bot = jnp.concatenate(
        [jnp.swapaxes(cov.x_theta, 1, 2), jnp.swapaxes(cov.x_theta[nb], 1, 2), jnp.broadcast_to(cov.theta, (F, K, K))],
        -1,
    )
    Cfull = jnp.concatenate([top, mid, bot], 1)  # (F, 2P + K, 2P + K)
    h = jnp.einsum("fmi,fij,fmj->fm", b.J, Cfull, b.J)
    N = data.mask.shape[1]
    Jl = b.J[:, : 2 * N].reshape(F, N, 2, -1)
    A = jnp.eye(2) - jnp.einsum("fnai,fij,fnbj->fnab", Jl, Cfull, Jl)  # redundancy blocks of the LEDs
    A = jnp.where(data.mask[..., None, None], A, jnp.eye(2))
    rl = b.r[:, : 2 * N].reshape(F, N, 2)
    led_stat = jnp.where(
        data.mask, jnp.einsum("fna,fnab,fnb->fn", rl, jnp.linalg.pinv(A, hermitian=True, rtol=1e-6), rl), 0.0
    )
    Lc = sol.factor.L
    info = jnp.einsum("fij,fkj->fik", Lc, Lc)
    S_free = sol.S * jnp.outer(data.free, data.free) + jnp.diag(1 - data.free)
    own, drop = _own_conditions(b.J, N, P, b.D if P == sm.SP else None)
    return Stats(cov.x, cov.theta, cov.x_theta, b.r, h, led_stat, _cond(info), _cond(S_free), b.cost, own, drop)


def _own_conditions(J, N, P=P, D=None):
    """Condition (correlation-scaled) of each frame's own information ``J_i^T J_i`` (its LED and
    IMU rows, its own pose; what the frame determines without its neighbour and the shared
    parameters), (F,), and of the same with each LED's two rows left out, (F, N). J (F, M, 2P + K).
    D (F, P, P): the information of each frame's state given its neighbours instead (a smoothed
    recording: the constant-velocity prior to both neighbours determines what the LEDs leave free)."""
    Ji = J[..., :P]
    H = jnp.einsum("fmi,fmj->fij", Ji, Ji) if D is None else D
    Jl = Ji[:, : 2 * N].reshape(Ji.shape[0], N, 2, P)
    H_drop = H[:, None] - jnp.einsum("fnai,fnaj->fnij", Jl, Jl)
    return _cond(H), _cond(H_drop)


def _cond(H):
    d = jnp.sqrt(jnp.clip(jnp.diagonal(H, axis1=-2, axis2=-1), 1e-300))
    Hn = H / d[..., :, None] / d[..., None, :]
    ev = jnp.linalg.eigvalsh(Hn)
    return ev[..., -1] / jnp.maximum(ev[..., 0], ev[..., -1] * 1e-300)


# ---------------------------------------------------------------- the user-facing solve


@dataclasses.dataclass
class RecordingSolution:
    """The recording's solution (numpy; F frames as given, not padded).

    position_m (F, 3), rvec (F, 3) world->camera at each frame's start; cov_pose (F, 6, 6)
    [rotation increment rad, position m] marginal over everything shared; sigma_position_m (F, 3);
    focal_px, sigma_focal_px; bias_rad (3,) roll, pitch, yaw offsets of the IMU (reading - truth)
    with sigma_bias_rad (3,) (nan where not estimated); sigma_imu_rad (2,) estimated noise of
    roll/pitch and yaw with their standard errors sigma_imu_se_rad (2,); pixel_factor (sigma_0,
    the factor on the decoder's centre covariances, estimated) and its standard error,
    pixel_factor_applied (the factor cov_pose is evaluated at: :func:`applied_pixel_variance`); status (F,) int
    codes; rms_px (F,); motion: "rolling-shutter" or "static"; velocity_mps (F, 3),
    angular_velocity_rad_s (F, 3) the motion used within each frame; uv_at_start (F, N, 2)
    the measured centres moved to the frame's start time and from the outline centre to the LED
    centre's image (so a per-frame pinhole model of the LED centres, as the model check's, fits
    them as this model fits the measurements);
    n_iter; loglik -2 log L of each motion model tried; redundancy of each variance group;
    rejected_leds (F, N) the LEDs rejected by their w-test, led_residual_px (F, N); set_aside (F,)
    the frames left out of the joint solve, because their own information (:attr:`Stats.cond_own`)
    is singular (status ill_conditioned: one such block would make every frame's covariance NaN),
    or an LED contradicts the model and the frame's pose is not determined without it (status
    inconsistent); process_noise (12,) the smoothed trajectory's estimated q (position q1, q2
    m^2/s^3, rotation q1, q2 rad^2/s^3, per axis, :mod:`occjax.geometry.smooth_prior`; None without ``smooth``), with velocity_mps / angular_velocity_rad_s its
    states' velocities."""

    position_m: np.ndarray
    rvec: np.ndarray
    cov_pose: np.ndarray
    sigma_position_m: np.ndarray
    focal_px: float
    sigma_focal_px: float
    bias_rad: np.ndarray
    sigma_bias_rad: np.ndarray
    sigma_imu_rad: np.ndarray
    sigma_imu_se_rad: np.ndarray
    pixel_factor: float
    pixel_factor_se: float
    pixel_factor_applied: float  # the factor the covariances carry (applied_pixel_variance)
    status: np.ndarray
    rms_px: np.ndarray
    motion: str
    velocity_mps: np.ndarray
    angular_velocity_rad_s: np.ndarray
    uv_at_start: np.ndarray
    n_iter: int
    loglik: dict
    redundancy: dict
    rejected_leds: np.ndarray  # (F, N) bool: LEDs left out as contradicting the model
    led_residual_px: np.ndarray  # (F, N) |model - measurement| px
    set_aside: np.ndarray  # (F,) bool: left out of the joint solve (status ill_conditioned / inconsistent)
    model: tuple = None  # (Data, Weights, theta) of the fit: its information at other poses (:func:`crlb_at`)
    process_noise: np.ndarray | None = None  # (12,) q of the smoothed trajectory (smooth_prior.GROUPS)
    n_rounds: int = 0  # LM solves of the chosen motion model's variance-component rounds (its n_iter's calls)


def _inv_sqrt_cov(cov):
    """Inverse Cholesky factors (..., 2, 2) of 2x2 covariances."""
    L = np.linalg.cholesky(cov)
    return np.linalg.inv(L)


def _attitude(R_cw):
    return np.stack(R_wc_to_attitude_np(np.swapaxes(np.asarray(R_cw), -1, -2)), -1)


def _wrap_np(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def solve_recording(
    uv_px,
    cov_px,
    leds_m,
    mask,
    *,
    radius_m=None,
    R0,
    C0,
    t_s,
    focal_px=None,
    focal_init_px=None,
    focal_prior=None,
    cx,
    cy,
    distortion=None,
    imu=None,
    imu_has=None,
    gyro=None,
    readout_axis="rows",
    row_time_s=None,
    exposure_s=None,
    max_gap_s=None,
    motion="auto",
    estimate_variances=True,
    max_vce_iter=12,
    bias_prior_rad=BIAS_PRIOR_RAD,
    typical_sigma_rad=TYPICAL_SIGMA_RAD,
    smooth=False,
) -> RecordingSolution:
    """Solve a recording's frames together (see the module docstring).

    uv_px (F, N, 2) px (measured outline centres); cov_px (F, N, 2, 2) px^2; leds_m (F, N, 3);
    mask (F, N); radius_m (F, N) LED disc radii (m; None or 0: the centres are the LEDs' images);
    R0 (F, 3, 3), C0 (F, 3): start poses (per-frame solutions; frames without one: any finite
    value); t_s (F,) frame start times (sorted); focal_px: known focal, or None to estimate one
    shared focal (from ``focal_init_px``, with ``focal_prior`` (mean, sigma) if given); cx, cy px;
    distortion: the lens, OpenCV's (k1, k2, p1, p2, k3) (None: pinhole; uv_px are then the
    measured, distorted centres, and uv_at_start is in the same pixels);
    imu (F, 3) roll, pitch, yaw rad and imu_has (F, 2) bool (roll/pitch, yaw present) or None;
    gyro (F, 3) rad/s camera axes (NaN rows: none) or None; readout_axis, row_time_s,
    exposure_s: the rolling shutter (row_time_s None: frames are instants); max_gap_s: frames
    further apart are not interpolated (None: 2.5 x the median spacing); motion: "auto" (the
    rolling-shutter model and the static one are both fitted, the likelier kept), "rolling-shutter"
    or "static"; smooth: the smoothed trajectory instead (each frame's state carries its velocities,
    a constant-velocity prior links consecutive frames with a process noise estimated from the data,
    :mod:`occjax.geometry.smooth_prior`; ``motion`` is then "smooth"; a frame with 2 LEDs takes part,
    determined through its neighbours)."""
    uv = np.asarray(uv_px, float)
    F0, N0 = uv.shape[:2]
    mask = np.asarray(mask, bool)
    n_led = mask.sum(1)
    has_imu = imu is not None
    imu = np.zeros((F0, 3)) if imu is None else np.asarray(imu, float)
    imu_has = np.zeros((F0, 2), bool) if imu_has is None else np.asarray(imu_has, bool)
    focal_known = focal_px is not None
    usable = (n_led >= 3) | ((n_led == 2) & imu_has[:, 0] & focal_known)
    if smooth and F0 > 1:
        usable = n_led >= 2  # the constant-velocity prior determines what two LEDs leave free
    set_aside = np.zeros(F0, int)  # frames set aside before the joint solve: their status code
    t = np.asarray(t_s, float)
    if motion not in ("auto", "rolling-shutter", "static"):
        raise ValueError(f"motion must be 'auto', 'rolling-shutter' or 'static', got {motion!r}")
    rs_possible = row_time_s is not None and F0 > 1
    if not rs_possible:
        motion = "static"
    smooth = bool(smooth) and F0 > 1
    if smooth:
        motion = "smooth"
    gap = max_gap_s
    if gap is None and F0 > 1:
        gap = 2.5 * float(np.median(np.diff(t)))
    tau = np.zeros((F0, N0))
    if rs_possible:
        from occjax.geometry.rolling_shutter import led_times

        tau = led_times(uv, readout_axis, row_time_s, exposure_s)
    gyro_on = np.zeros(F0, bool) if gyro is None else np.all(np.isfinite(gyro), 1)
    omega = np.where(gyro_on[:, None], np.nan_to_num(gyro) if gyro is not None else 0.0, 0.0)

    # padding to shape buckets
    Fp, Np = recording_bucket(F0), bucket(max(N0, 1))
    padF = lambda a, v=0: pad_axis0(a, Fp, v)
    padN = lambda a, v=0: (
        np.concatenate([a, np.full(a.shape[:1] + (Np - a.shape[1],) + a.shape[2:], v, a.dtype)], 1)
        if a.shape[1] < Np
        else a
    )
    cov = np.asarray(cov_px, float)
    cov = np.where(mask[..., None, None], cov, np.eye(2))
    Linv = _inv_sqrt_cov(cov)
    f_ref = float(focal_px if focal_known else (focal_init_px or 1000.0))
    free = np.array([imu_has[:, 0].any(), imu_has[:, 0].any(), imu_has[:, 1].any(), not focal_known], float)
    fp = np.zeros(2) if focal_prior is None or focal_known else np.array([focal_prior[0], 1.0 / focal_prior[1]])
    radius = np.zeros((F0, N0)) if radius_m is None else np.where(mask, np.nan_to_num(np.asarray(radius_m, float)), 0.0)
    dist = np.zeros(0)  # pinhole
    if distortion is not None and np.any(np.asarray(distortion, float)):
        d = np.asarray(distortion, float).ravel()
        if d.size > 5:
            raise ValueError(f"distortion: only (k1, k2, p1, p2, k3) are modelled, got {d.size} coefficients")
        dist = np.zeros(5)
        dist[: d.size] = d
    R0 = np.where(np.all(np.isfinite(R0), (1, 2))[:, None, None], R0, np.eye(3))
    C0 = np.where(np.all(np.isfinite(C0), 1)[:, None], C0, 0.0)

    def data_for(plan, usable):
        nb, dt = neighbours(t, usable, gap if gap is not None else 0.0)
        anchor = ~usable
        cv_dt = np.zeros(F0)
        if plan == "smooth":  # no interpolation: the state's velocities; the prior links i, i + 1
            cv_dt = sm.links(t, usable, gap if gap is not None else 0.0)
            nb = np.where(cv_dt > 0, np.arange(F0) + 1, np.arange(F0))
            dt = np.where(cv_dt > 0, cv_dt, np.inf)
        if plan in ("static", "smooth"):
            s = np.zeros((F0, N0))
            nbp = nb if plan == "smooth" else np.arange(F0)
        else:
            s = np.where(np.isfinite(dt)[:, None], tau / np.where(np.isfinite(dt), dt, 1.0)[:, None], 0.0)
            nbp = nb
        s_rot = np.where(gyro_on[:, None], 0.0, s)
        om = omega if plan == "rolling-shutter" else np.zeros_like(omega)
        idx_pad = np.concatenate([nbp, np.arange(F0, Fp)])
        return Data(
            uv=np.asarray(padF(padN(uv))),
            Linv=np.asarray(padF(padN(Linv, 0.0), 0.0) + _eye_pad(F0, Fp, N0, Np)),
            leds=np.asarray(padF(padN(np.asarray(leds_m, float)))),
            radius=np.asarray(padF(padN(radius))),
            mask=np.asarray(padF(padN(mask & usable[:, None], False), False)),
            tau=np.asarray(padF(padN(tau))),
            s_pos=np.asarray(padF(padN(s))),
            s_rot=np.asarray(padF(padN(s_rot))),
            nb=np.asarray(idx_pad),
            omega=np.asarray(padF(om)),
            imu=np.asarray(padF(imu)),
            imu_rp=np.asarray(padF(imu_has[:, 0] & usable, False)),
            imu_yaw=np.asarray(padF(imu_has[:, 1] & usable, False)),
            R0=np.asarray(np.concatenate([R0, np.broadcast_to(np.eye(3), (Fp - F0, 3, 3))])),
            anchor=np.asarray(padF(anchor, True)),
            cx=np.asarray(float(cx)),
            cy=np.asarray(float(cy)),
            f_ref=np.asarray(f_ref),
            focal_prior=np.asarray(fp),
            bias_w=np.asarray(1.0 / np.asarray(bias_prior_rad, float)),
            free=np.asarray(free),
            dist=np.asarray(dist),
            axis=np.asarray(line_axis(readout_axis)),
            cv_dt=np.asarray(padF(cv_dt)),
            cv_w=np.asarray(1.0 / np.sqrt(sm.TYPICAL_Q)),
        ), dt

    X0 = np.zeros((Fp, P))
    X0[:F0, 3:] = C0
    if smooth:
        X0 = sm.start_state(C0, Fp)
    att = _attitude(R0)
    d_att = _wrap_np(imu - att)
    good = usable & (n_led >= 4)
    theta0 = np.zeros(K)
    for j, col in ((0, 0), (1, 1), (2, 2)):
        on = imu_has[:, 0 if j < 2 else 1] & (good if good.any() else usable)
        if free[j] and on.any():
            theta0[j] = float(np.median(d_att[on, col]))
    s0 = np.asarray(typical_sigma_rad, float)

    # A frame whose own rows do not determine its pose (3 near-collinear LEDs without the IMU, 2
    # LEDs and a level IMU ...) has a singular diagonal block: its Cholesky is NaN and the NaN runs
    # through every later block and the Schur complement into every frame's covariance. Such
    # frames are set aside (held at their start, status ill_conditioned) before the joint solve.
    w0 = Weights(np.asarray(1.0), np.asarray(1.0 / s0[0]), np.asarray(1.0 / s0[1]))
    # (with the discs' outline offsets, which depend on the rotation: three collinear discs come out
    # "determined" at ~1e12 through them alone; judging the LEDs as points would set those frames
    # aside, but on paper-walk-1mps without an IMU that exposes runs of wrong rolling-shutter fits
    # at ~1 mm sigma, which the recording's scatter now sets aside: docs/recording-model.md)
    d0 = data_for("smooth" if smooth else "static", usable)[0]
    # the LM and the solution points have these shapes too: in a cold process they compile on
    # another core while the statistics below compile here (occjax.compiled.precompile)
    compiled.precompile(levenberg_marquardt, X0, theta0, d0, w0)
    compiled.precompile(_model_points, X0, theta0, d0)
    cond0 = np.asarray(statistics(X0, theta0, d0, w0).cond_own)[:F0]
    set_aside[usable & ~(cond0 < MAX_COND)] = int(Status.ill_conditioned)
    usable = usable & (set_aside == 0)

    # an LED is rejected only while its frame stays determined: 3 LEDs, or 2 with the IMU and a known
    # focal, and its own information without the LED well conditioned (_fit_variances)
    min_leds = padF(np.where(imu_has[:, 0] & focal_known, 2, 3), 3)
    if smooth:
        min_leds = padF(np.full(F0, 3), 3)
    plans = ["static", "rolling-shutter"] if motion == "auto" else [motion]
    for attempt in range(2):
        fits = {}
        start = (X0, theta0)
        for plan in plans:
            data, dt = data_for(plan, usable)
            fit = lambda start, data, update=None: _fit_variances(
                start, data, s0, estimate_variances and has_imu, estimate_variances, max_vce_iter, min_leds, update
            )
            res = _fit_smooth(fit, start, data, estimate_variances) if plan == "smooth" else fit(start, data)
            fits[plan] = (dt, res)
            start = (res["X"], res["theta"])
        loglik = {k: float(v[1]["m2loglik"]) for k, v in fits.items()}
        score = loglik if len(fits) < 2 else _common_chi2(fits)
        chosen = min(score, key=score.get)
        dt, res = fits[chosen]
        # set aside, and the recording solved again: a frame that became rank-deficient at the
        # solution, and one with an LED that contradicts the model but without which the frame's
        # pose is not determined (3 LEDs of which 2 near-collinear with the camera ...). A fit in
        # which most frames come out so (NaN, a fault all frames share) is left as it is: the
        # caller's fault test takes it (occjax.locate.gross_fault).
        singular = usable & (np.asarray(res["stats"].cond_own)[:F0] >= MAX_COND)
        contradicted = usable & res["contradicted"][:F0]
        n_out = int((singular | contradicted).sum())
        if n_out == 0 or 2 * n_out > usable.sum() or attempt:
            break
        set_aside[contradicted] = int(Status.inconsistent)
        set_aside[singular] = int(Status.ill_conditioned)
        usable = usable & (set_aside == 0)
    data = res["data"]
    return _solution(data, res, chosen, F0, N0, usable, focal_known, free, loglik, dt, gyro_on, omega, set_aside)


def _eye_pad(F0, Fp, N0, Np):
    """Identity whitening in padded LED slots / frames (finite filler)."""
    out = np.zeros((Fp, Np, 2, 2))
    out[:F0, N0:] = np.eye(2)
    out[F0:] = np.eye(2)
    return out


def _fit_smooth(fit, start, data: Data, estimate):
    """The smoothed recording's fit: ``fit(start, data, update)`` (:func:`_fit_variances`) with the
    process noise q as more variance components, updated by Foerstner's rule in the same rounds
    (:func:`occjax.geometry.smooth_prior.update_q`; held fixed at its start when not ``estimate``).
    Returns the fit with ``q`` (4,) and its variance groups added."""
    linked = np.asarray(data.cv_dt) > 0
    N = np.asarray(data.mask).shape[1]

    def update(data, st):
        q = 1.0 / np.asarray(data.cv_w, float) ** 2
        q_new, _ = sm.update_q(q, st.r, st.h, linked, 2 * N)
        return data._replace(cv_w=np.asarray(1.0 / np.sqrt(q_new))), float(np.max(np.abs(np.sqrt(q_new / q) - 1)))

    res = fit(start, data, update if estimate else None)
    q = 1.0 / np.asarray(res["data"].cv_w, float) ** 2
    _, groups = sm.update_q(q, res["stats"].r, res["stats"].h, linked, 2 * N)
    res["q"] = q
    res["groups"] = {**res["groups"], **groups}
    return res


SHRINK_SIGMAS = 2.0
"""The pixel variance factor sigma_0 shrinks the decoder's covariances (below 1) only where its
estimate is below 1 by more than this many of its standard errors (:func:`applied_pixel_variance`)."""


def applied_pixel_variance(s2, redundancy):
    """The pixel variance factor sigma_0^2 the reported covariance is evaluated at, from its REML
    estimate ``s2`` over ``redundancy`` degrees of freedom: the estimate where it is >= 1 (the
    LED centres scatter more than their covariances: sigma grows with it, significant or not) or
    significantly below 1 (``sqrt(s2) < 1 - SHRINK_SIGMAS se0``, ``se0 = 1 / sqrt(2 (rho +
    PRIOR_DOF))`` the estimate's standard error if the decoder's covariance were right: the test of
    sigma_0 = 1 at ~2.3 % one-sided), else 1. A factor below 1 is never taken on the estimate's own
    noise: a recording with few LEDs (se 0.1-0.2) would shrink its sigma by chance half the time,
    and the covariance it would shrink is the decoder's conservative one (its pixel-scale floor,
    docs/decoder.md)."""
    s = float(np.sqrt(s2))
    se0 = 1.0 / np.sqrt(2 * max(redundancy + PRIOR_DOF, 1e-9))
    return float(s2) if s >= 1.0 or s < 1.0 - SHRINK_SIGMAS * se0 else 1.0


LED_TEST_CHI2 = 13.8155  # chi-square(2) quantile at 1 - 1e-3: an LED whose residual exceeds it is rejected
CHI2_2_MEDIAN = 2.0 * np.log(2.0)


def _gross_and_settled(st, drop, s2_fitted, s2_new) -> bool:
    """Whether a round of :func:`_fit_variances` has decided that the fit is a gross fault: its LM
    did not converge, its pixel variance factor exceeds :data:`check.MAX_VARIANCE_FACTOR` (100x in
    sigma: a fault, not a noise level) both at the weights it was fitted with and re-estimated,
    and the round rejected no LED (the data stay as they are).

    Such a fit (two IDs swapped in the map, an IMU in degrees) has no minimum to converge to:
    frames move off along the directions the fault opened (cameras running away to where their
    LEDs image near one point, the cost falling ever more slowly), and each further round is
    ``max_iter`` LM iterations at a re-estimated noise level of a fault (datasets/default, two IDs
    swapped: eight rounds of 400 iterations, s2 from 5.5e7 to 3.3e7). The caller's verdict (a
    pixel factor over 3: ``occjax.locate.gross_fault``) is the same at either."""
    return not bool(st.converged) and not drop.any() and min(s2_fitted, s2_new) > MAX_VARIANCE_FACTOR


def _fit_variances(start, data: Data, s0, estimate_imu, estimate_pix, max_iter, min_leds, update=None):
    """LM, Foerstner's variance-component updates and the rejection of LEDs that contradict the
    model (the largest w-test per frame above :data:`LED_TEST_CHI2`, on a robust pixel scale, while
    the frame keeps ``min_leds`` (F,)), alternated until nothing changes, or until a round shows the
    fit to be a gross fault (:func:`_gross_and_settled`: that round's fit is returned). update: None,
    or ``update(data, stats) -> (data, relative change)``, more variance components held in
    ``data`` (the smoothed trajectory's process noise, :func:`_fit_smooth`), updated in the same
    rounds."""
    sig = np.array(s0, float)  # roll/pitch, yaw
    s2_pix = 1.0
    X, theta = start
    mask0 = np.asarray(data.mask)
    mask = mask0.copy()
    F, N = mask.shape
    M = 2 * N + 3 + (sm.ROWS if np.shape(X)[1] == sm.SP else 0)  # a smoothed state: its prior's rows
    rows_rp = np.zeros((F, M), bool)
    rows_rp[:, 2 * N : 2 * N + 2] = np.asarray(data.imu_rp)[:, None]
    rows_y = np.zeros((F, M), bool)
    rows_y[:, 2 * N + 2] = np.asarray(data.imu_yaw)
    n_iter = n_rounds = 0
    contradicted = np.zeros(F, bool)
    stopped = False
    for _ in range(max_iter):
        rows_pix = np.concatenate([np.repeat(mask, 2, axis=1), np.zeros((F, M - 2 * N), bool)], 1)
        w = Weights(np.asarray(1 / np.sqrt(s2_pix)), np.asarray(1 / sig[0]), np.asarray(1 / sig[1]))
        st = levenberg_marquardt(X, theta, data, w)
        X, theta = st.X, st.theta
        n_iter += int(st.it)
        n_rounds += 1
        stats = statistics(X, theta, data, w)
        r2 = np.asarray(stats.r) ** 2
        red = 1.0 - np.asarray(stats.h)
        new_sig, new_pix = sig.copy(), s2_pix
        groups = {}
        for g, rows, s_old, prior in (
            ("imu_rp", rows_rp, sig[0] ** 2, s0[0] ** 2),
            ("imu_yaw", rows_y, sig[1] ** 2, s0[1] ** 2),
            ("pixels", rows_pix, s2_pix, 1.0),
        ):
            ssq, rho, n = float(r2[rows].sum()) * s_old, float(red[rows].sum()), int(rows.sum())
            groups[g] = {"n": n, "redundancy": rho, "ssq": ssq}
            if n == 0:
                continue
            est = (ssq + PRIOR_DOF * prior) / (max(rho, 0.0) + PRIOR_DOF)
            if g == "imu_rp" and estimate_imu:
                new_sig[0] = np.sqrt(est)
            elif g == "imu_yaw" and estimate_imu:
                new_sig[1] = np.sqrt(est)
            elif g == "pixels" and estimate_pix:
                new_pix = est
        # LEDs that contradict the model, on a scale the outliers themselves cannot inflate
        T = np.asarray(stats.led_stat) * s2_pix  # at sigma_0 = 1
        robust_s2 = float(np.median(T[mask])) / CHI2_2_MEDIAN if mask.any() else 1.0
        Tr = np.where(mask, T / max(robust_s2, 1e-12), 0.0)
        worst = np.argmax(Tr, 1)
        determined = np.asarray(stats.cond_drop)[np.arange(F), worst] < MAX_COND_DROP
        fails = (Tr[np.arange(F), worst] > LED_TEST_CHI2) & (mask.sum(1) > min_leds)
        drop = fails & determined
        contradicted = fails & ~determined  # the LED contradicts the model, the frame needs it
        change = max(np.max(np.abs(new_sig / sig - 1)), abs(np.sqrt(new_pix / s2_pix) - 1))
        if _gross_and_settled(st, drop, s2_pix, new_pix):
            stopped = True  # this round's fit, at the weights it was fitted with, is the answer
            break
        sig, s2_pix = new_sig, new_pix
        if update is not None:
            data, c_more = update(data, stats)
            change = max(change, c_more)
        if drop.any():
            mask[np.flatnonzero(drop), worst[drop]] = False
            data = data._replace(mask=mask.copy())
        elif change < 1e-3:
            break
    if not stopped:
        w = Weights(np.asarray(1 / np.sqrt(s2_pix)), np.asarray(1 / sig[0]), np.asarray(1 / sig[1]))
        st = levenberg_marquardt(X, theta, data, w)
        stats = statistics(st.X, st.theta, data, w)
        n_iter += int(st.it)
        n_rounds += 1
    m2 = _m2loglik(float(stats.cost), groups, sig, s2_pix, mask, mask0)
    # the reported covariance at the applied factor (the fit and its likelihood at the estimate)
    s2_applied = applied_pixel_variance(s2_pix, groups["pixels"]["redundancy"]) if estimate_pix else s2_pix
    if s2_applied != s2_pix:
        w = w._replace(pix=np.asarray(1 / np.sqrt(s2_applied)))
        stats = statistics(st.X, st.theta, data, w)
    return dict(
        X=st.X, theta=st.theta, converged=bool(st.converged), n_iter=n_iter, n_rounds=n_rounds, stats=stats,
        sigma_imu=sig, s2_pix=s2_pix, s2_applied=s2_applied, groups=groups, m2loglik=m2, weights=w, data=data,
        rejected=mask0 & ~mask, contradicted=contradicted,
    )  # fmt: skip


def _common_chi2(fits):
    """The motion models' fits compared on the same observations at the same noise levels: per
    model, over every LED it was given (the ones it rejected included) ``min(|r|^2, LED_TEST_CHI2)``
    and the IMU rows' ``|r|^2``, whitened by the geometric mean of the models' estimated noise
    levels (pixel factor, IMU roll/pitch and yaw). Each model's profile likelihood
    (:func:`_m2loglik`, at its own levels) favours the model that rejects what it cannot explain:
    rejecting an LED removes the redundancy that showed the misfit, and the remaining residuals and
    noise estimates shrink (paper-walk with 1 deg of IMU noise: the static model rejected 62 LEDs,
    its pixel factor came out 0.90 and its IMU noise 0.59 deg against the rolling-shutter model's
    1.18 and 0.90 deg, truth 1 deg, and it won by 39 in -2 log L). Returns {plan: chi2}."""
    s2 = np.sqrt(np.prod([f[1]["s2_pix"] for f in fits.values()]))
    sig = np.sqrt(np.prod([f[1]["sigma_imu"] for f in fits.values()], 0))
    w = Weights(np.asarray(1 / np.sqrt(s2)), np.asarray(1 / sig[0]), np.asarray(1 / sig[1]))
    out = {}
    for plan, (_, res) in fits.items():
        data = res["data"]
        mask0 = np.asarray(data.mask) | np.asarray(res["rejected"])
        r, _ = residuals_program(res["X"], res["theta"], data._replace(mask=mask0), w)
        r = np.asarray(r)
        N = mask0.shape[1]
        led = np.sum(r[:, : 2 * N].reshape(-1, N, 2) ** 2, -1)
        out[plan] = float(np.sum(np.where(mask0, np.minimum(led, LED_TEST_CHI2), 0.0)) + np.sum(r[:, 2 * N :] ** 2))
    return out


def _m2loglik(cost, groups, sig, s2_pix, mask, mask0):
    """-2 log-likelihood of a fit (up to a constant), on which the motion models are compared:
    the whitened cost plus ``n_g log sigma_g^2`` per variance group, and for every LED the fit
    rejected (``mask0 & ~mask``) the value of a residual at the rejection threshold,
    ``LED_TEST_CHI2 + 2 log sigma_0^2`` (a truncated Gaussian, as in MSAC: Torr and Zisserman
    2000). Without that term a model would gain likelihood by rejecting the LEDs it cannot
    explain: the static model on a walking camera rejected 63 of 447 LEDs and won."""
    m2 = cost
    for g, s2 in (("imu_rp", sig[0] ** 2), ("imu_yaw", sig[1] ** 2)):
        m2 += groups[g]["n"] * np.log(s2)
    n_kept, n_rej = int(mask.sum()), int((mask0 & ~mask).sum())
    return m2 + 2 * n_kept * np.log(s2_pix) + n_rej * (LED_TEST_CHI2 + 2 * np.log(s2_pix))


# exported_jit: traced once per machine, not per process (occjax.compiled)
@exported_jit(name="geometry.recording.model_points", fast_compile=True)
def _model_points(X, theta, data: Data):
    """(F, N, 2) the model's outline centres at each LED's own time, (F, N, 2) the LED centres'
    images at the frame start, (F, N) depths, at the solution (X, theta)."""
    fr = _frames(data)

    def per_frame(x_i, x_n, d, R0_n):
        Rj, Cj = led_poses(x_i, x_n, d, R0_n)
        fx = d.f_ref * jnp.exp(theta[3])
        uv_t, z = project_at(Rj, Cj, d.leds, fx, d.cx, d.cy, d.radius, lens(d.dist), axis=d.axis)
        R_i, C_i = frame_pose(x_i, d.R0)
        N = d.leds.shape[0]
        Rb, Cb = jnp.broadcast_to(R_i, (N, 3, 3)), jnp.broadcast_to(C_i, (N, 3))
        uv_0, _ = project_at(Rb, Cb, d.leds, fx, d.cx, d.cy, distortion=lens(d.dist))
        return uv_t, uv_0, z  # model (own time, outline centre); LED centre at the frame start

    return jax.vmap(per_frame)(X, X[data.nb], fr, data.R0[data.nb])


def _solution(data: Data, res, motion, F0, N0, usable, focal_known, free, loglik, dt, gyro_on, omega, set_aside):
    st: Stats = res["stats"]
    X = np.asarray(res["X"])[:F0]
    theta = np.asarray(res["theta"])
    R = so3_exp_np(X[:, :3]) @ np.asarray(data.R0)[:F0]
    C = X[:, 3:6]
    smooth = X.shape[1] == sm.SP
    cov_x = np.asarray(st.cov_x)[:F0, :P, :P]
    cov_t = np.asarray(st.cov_theta)
    f = float(data.f_ref) * float(np.exp(theta[3]))
    sig_t = np.sqrt(np.clip(np.diag(cov_t), 0, None))
    sigma_bias = np.where(free[:3] > 0, sig_t[:3], np.nan)
    sigma_f = f * sig_t[3] if not focal_known else 0.0
    # residuals in px (unwhitened) and LED centres moved to the frame start
    uv_t, uv_0, z = (np.asarray(a)[:F0, :N0] for a in _model_points(res["X"], res["theta"], data))
    m = np.asarray(data.mask)[:F0, :N0]
    uv_obs = np.asarray(data.uv)[:F0, :N0]
    err = np.where(m[..., None], uv_t - uv_obs, 0.0)
    rms = np.sqrt(np.sum(err**2, (1, 2)) / np.maximum(m.sum(1), 1))
    uv_start = uv_obs - (uv_t - uv_0)
    finite = np.all(np.isfinite(C), 1) & np.all(np.isfinite(cov_x), (1, 2))
    cond = np.asarray(st.cond)[:F0]
    status = np.full(F0, int(Status.ok))
    status = np.where(~(cond < MAX_COND), int(Status.ill_conditioned), status)
    if not float(st.cond_theta) < MAX_COND:
        status[:] = int(Status.ill_conditioned)
    status = np.where(np.any(m & (z <= Z_MIN), 1), int(Status.behind_camera), status)
    status = np.where(~res["converged"] & usable, int(Status.not_converged), status)
    status = np.where(~finite, int(Status.nonfinite), status)
    status = np.where(~usable, int(Status.too_few_leds), status)
    status = np.where(set_aside > 0, set_aside, status)
    # velocities used within each frame (for the report)
    nbv = np.asarray(data.nb)[:F0]
    has_nb = (nbv != np.arange(F0)) & np.isfinite(dt)
    dts = np.where(has_nb, dt, 1.0)
    Rn = R[np.minimum(nbv, F0 - 1)]
    vel = np.where(has_nb[:, None], (C[np.minimum(nbv, F0 - 1)] - C) / dts[:, None], 0.0)
    phi = so3_log_np(R @ np.swapaxes(Rn, 1, 2))
    ang = np.where(gyro_on[:, None], omega, np.where(has_nb[:, None], phi / dts[:, None], 0.0))
    if motion == "static":
        vel, ang = np.zeros_like(vel), np.zeros_like(ang)
    if smooth:
        vel, ang = X[:, 9:12], X[:, 6:9]
    sig_imu = res["sigma_imu"]
    g = res["groups"]
    se = lambda s, rho: s / np.sqrt(2 * max(rho + PRIOR_DOF, 1e-9))
    return RecordingSolution(
        position_m=C,
        rvec=so3_log_np(R),
        cov_pose=cov_x,
        sigma_position_m=np.sqrt(np.clip(np.diagonal(cov_x[:, 3:, 3:], axis1=1, axis2=2), 0, None)),
        focal_px=f,
        sigma_focal_px=float(sigma_f),
        bias_rad=np.where(free[:3] > 0, theta[:3], np.nan),
        sigma_bias_rad=sigma_bias,
        sigma_imu_rad=np.asarray(sig_imu),
        sigma_imu_se_rad=np.array(
            [se(sig_imu[0], g["imu_rp"]["redundancy"]), se(sig_imu[1], g["imu_yaw"]["redundancy"])]
        ),
        pixel_factor=float(np.sqrt(res["s2_pix"])),
        pixel_factor_se=float(se(np.sqrt(res["s2_pix"]), g["pixels"]["redundancy"])),
        pixel_factor_applied=float(np.sqrt(res["s2_applied"])),
        status=status,
        rms_px=rms,
        motion=motion,
        velocity_mps=vel,
        angular_velocity_rad_s=ang,
        uv_at_start=uv_start,
        n_iter=res["n_iter"],
        n_rounds=res["n_rounds"],
        loglik=loglik,
        redundancy={k: v["redundancy"] for k, v in g.items()},
        rejected_leds=np.asarray(res["rejected"])[:F0, :N0],
        set_aside=set_aside > 0,
        model=(data, res["weights"], np.asarray(res["theta"])),
        process_noise=None if not smooth else np.asarray(res["q"]),
        led_residual_px=np.linalg.norm(
            np.where(
                np.asarray(data.mask)[:F0, :N0, None] | np.asarray(res["rejected"])[:F0, :N0, None], uv_t - uv_obs, 0.0
            ),
            axis=-1,
        ),
    )


def crlb_at(sol: RecordingSolution, R_wc, C, bias_rad=None, velocities=None):
    """Cramer-Rao bound of the camera centres at given poses: the inverse of the fit's own Fisher
    information (its motion model, LEDs, noise levels and shared parameters; marginal over the
    offsets, the focal and the neighbours) evaluated at world->camera rotations R_wc (F, 3, 3) and
    centres C (F, 3) m, e.g. the simulator's truth, with the IMU offsets ``bias_rad`` (3,) (None:
    the fit's). A smoothed fit's velocities are the fit's (``velocities``: (w (F, 3) rad/s camera
    axes, v (F, 3) m/s) instead). Returns (F, 3) m, one sigma; frames the fit left out are NaN."""
    data, w, theta = sol.model
    F0 = len(C)
    R0 = np.asarray(data.R0)
    smooth = sol.process_noise is not None
    X = np.zeros((R0.shape[0], sm.SP if smooth else P))
    X[:F0, :3] = so3_log_np(np.asarray(R_wc, float) @ np.swapaxes(R0[:F0], 1, 2))
    X[:F0, 3:6] = np.asarray(C, float)
    if smooth:
        wv = (sol.angular_velocity_rad_s, sol.velocity_mps) if velocities is None else velocities
        X[:F0, 6:9], X[:F0, 9:12] = (np.asarray(a, float) for a in wv)
    th = np.array(theta, float)
    if bias_rad is not None:
        th[:3] = np.where(np.asarray(data.free)[:3] > 0, np.asarray(bias_rad, float), th[:3])
    cov = np.asarray(statistics(X, th, data, w).cov_x)[:F0, 3:6, 3:6]
    out = np.sqrt(np.clip(np.diagonal(cov, axis1=1, axis2=2), 0, None))
    return np.where(np.asarray(data.anchor)[:F0, None], np.nan, out)

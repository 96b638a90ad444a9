"""Model check of a fix: are the residuals at the solution what the noise model says they are?

Under the measurement model (LED centres with Gaussian noise of covariance ``cov_px``, IMU roll
and pitch with sigma ``imu_sigma_rad``, a focal prior with sigma ``focal_sigma_px``) the whitened
residual vector ``r`` (2N + 3,) at the least-squares solution is, to first order,
``r = (I - H) eps`` with ``eps ~ N(0, I)`` and the hat matrix ``H = J (J^T J)^-1 J^T`` of the
whitened Jacobian ``J`` (rows of absent observations are zero). Hence

- ``chi2 = |r|^2 ~ chi-square(m - k)``, m the number of observations, k the number of estimated
  parameters (6 for the pose, + 1 for a free focal length, + 2 for a free principal point): the
  **global test**, p-value ``P(chi2_{m-k} > chi2)``;
- for a block b of residuals (one LED's two coordinates, the IMU's roll and pitch, the focal
  prior) ``r_b ~ N(0, A_b)`` with ``A_b = (I - H)_bb`` (its eigenvalues are the block's
  *redundancy numbers*, in [0, 1]), so ``T_b = r_b^T A_b^+ r_b ~ chi-square(rank A_b)``: the
  block's own test (Baarda's w-test for a block). A block with redundancy 0 (e.g. the IMU when
  vision cannot see roll/pitch, the focal prior of a level camera) determines its parameters on
  its own: its residual is zero whatever its error, and the test says so (dof 0, p = nan).

The frame passes when every test it can perform (global; IMU and focal prior when present and
testable) has ``p >= alpha / n_tests`` (Bonferroni: the false-alarm rate of a frame whose data
follow the model is at most ``alpha``). LED blocks are diagnostics (which LED is off, by how
much), not part of the verdict: the global test contains them and the hypothesis search
(:mod:`occjax.geometry.hypotheses`) decides which LED to reject.

The test level is :data:`ALPHA` = 1e-3 per frame (about one good frame in a thousand flagged).
Everything here is JAX, batched with ``vmap``; see docs/model-check.md for the derivation, what
the check can and cannot see, and its measured false-alarm rate.
"""

from __future__ import annotations

from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.scipy.special as jsp
import numpy as np
import scipy.special

from occjax.compiled import exported_jit
from occjax.geometry.camera import (
    AbstractDistortion,
    Camera,
    NoDistortion,
    normalised_rays,
    pinhole,
    project_camera_points,
)
from occjax.geometry.observations import Observations
from occjax.geometry.padding import pad_axis0
from occjax.geometry.residual import camera_points, residuals, wrap_angle
from occjax.geometry.rotation import R_wc_to_attitude, so3_exp

ALPHA = 1e-3
"""Test level per frame: the share of frames that follow the model and are still flagged."""
REDUNDANCY_TOL = 1e-6
"""Eigenvalues of a block's ``(I - H)_bb`` below this are treated as 0 (no redundancy)."""


class Pose(NamedTuple):
    """A solution to check: R_cw (3, 3) world->camera, C (3,) camera centre m, focal, cx, cy px;
    the lens (distortion, known) comes with it so the check sees the solver's model."""

    R_cw: jnp.ndarray
    C: jnp.ndarray
    focal_px: jnp.ndarray
    cx: jnp.ndarray
    cy: jnp.ndarray
    distortion: AbstractDistortion = NoDistortion()

    @property
    def camera(self) -> Camera:
        return pinhole(self.focal_px, self.cx, self.cy, distortion=self.distortion)


class FixCheck(eqx.Module):
    """Result of :func:`check_fix` (leading batch dim when batched). Statistics are chi-square values."""

    chi2: jnp.ndarray  # () |r|^2 of the whitened residuals
    dof: jnp.ndarray  # () observations - parameters
    undetermined: jnp.ndarray  # () parameters the fix's own rows leave free (:data:`WEAK_SINGULAR`: 3 LEDs on a line)
    p_value: jnp.ndarray  # () global test (nan when dof <= 0)
    led_stat: jnp.ndarray  # (N,) per-LED block statistic (2 dof unless an LED has no redundancy)
    led_dof: jnp.ndarray  # (N,)
    led_p: jnp.ndarray  # (N,)
    led_residual_px: jnp.ndarray  # (N,) |projection - measurement| px (0 where masked)
    led_loglik: jnp.ndarray  # (N,) Gaussian log-density of each LED's residual (0 where masked)
    imu_stat: jnp.ndarray  # () IMU roll/pitch block statistic
    imu_dof: jnp.ndarray  # ()
    imu_p: jnp.ndarray  # ()
    imu_residual_rad: jnp.ndarray  # (2,) fitted - measured roll, pitch
    focal_stat: jnp.ndarray  # () focal-prior statistic
    focal_dof: jnp.ndarray  # ()
    focal_p: jnp.ndarray  # ()
    prior_loglik: jnp.ndarray  # () Gaussian log-density of the present priors' residuals
    passed: jnp.ndarray  # () bool: every performed test has p >= alpha / n_tests


# ---------------------------------------------------------------- statistics


def chi2_sf(x, dof):
    """P(chi-square_dof > x); nan where dof <= 0. Any shapes (broadcast)."""
    dof = jnp.asarray(dof, jnp.float64)
    ok = dof > 0
    return jnp.where(ok, jsp.gammaincc(jnp.where(ok, dof, 1.0) / 2.0, jnp.maximum(x, 0.0) / 2.0), jnp.nan)


def block_statistic(r_b, A_b, valid=True):
    """``r_b^T A_b^+ r_b`` and ``rank(A_b)`` for a residual block r_b (n,) with covariance A_b (n, n).

    Eigen-directions with redundancy below :data:`REDUNDANCY_TOL` are left out (they carry no test).
    Returns (stat (), dof ()) with dof an integer-valued float; 0, 0 where not ``valid``."""
    lam, V = jnp.linalg.eigh(A_b)
    keep = lam > REDUNDANCY_TOL
    proj = V.T @ r_b
    stat = jnp.sum(jnp.where(keep, proj**2 / jnp.where(keep, lam, 1.0), 0.0))
    dof = jnp.sum(keep).astype(jnp.float64)
    return jnp.where(valid, stat, 0.0), jnp.where(valid, dof, 0.0)


WEAK_SINGULAR = 1e-7
"""A direction of the (column-scaled) Jacobian whose singular value is below this fraction of the
largest (information condition above 1e14, the solvers' ``ill_conditioned``: 3 LEDs on a line) is
left free by the fix's own rows (``FixCheck.undetermined``): a smoothed recording fixes it through
the neighbouring frames, which the frame's own test cannot check."""


def check_residuals(r, J, valid, n_leds: int, alpha: float = ALPHA):
    """Tests of one fix from its whitened residuals and Jacobian (the solver-independent core).

    r (2N + 3,): LED residuals (row-major, x then y per LED), IMU roll, pitch, focal prior; J
    (2N + 3, k) d r / d (estimated parameters) at the solution (any parametrisation: the hat
    matrix does not depend on it); valid (2N + 3,) bool: rows that are observations (masked
    LEDs and absent priors False). Returns a dict of the statistics of :class:`FixCheck`
    (without the pixel/log-likelihood fields)."""
    n = n_leds
    r = jnp.where(valid, r, 0.0)
    J = jnp.where(valid[:, None], J, 0.0)
    scale = jnp.sqrt(jnp.sum(J * J, 0))
    Jn = J / jnp.where(scale > 0, scale, 1.0)
    U, s, _ = jnp.linalg.svd(Jn, full_matrices=False)
    Q = U * (s > s[0] * 1e-10)  # orthonormal basis of the column space (M, k); dropped columns zero
    rank = jnp.sum(s > s[0] * 1e-10)
    m = jnp.sum(valid)
    chi2 = jnp.sum(r * r)
    dof = (m - rank).astype(jnp.float64)
    p = chi2_sf(chi2, dof)

    eye2 = jnp.eye(2)
    Ql = Q[: 2 * n].reshape(n, 2, -1)
    A_led = eye2 - Ql @ jnp.swapaxes(Ql, -1, -2)
    led_valid = valid[: 2 * n : 2]
    led_stat, led_dof = jax.vmap(block_statistic)(r[: 2 * n].reshape(n, 2), A_led, led_valid)
    Qi = Q[2 * n : 2 * n + 2]
    imu_valid = valid[2 * n]
    imu_stat, imu_dof = block_statistic(r[2 * n : 2 * n + 2], eye2 - Qi @ Qi.T, imu_valid)
    Qf = Q[2 * n + 2 : 2 * n + 3]
    focal_valid = valid[2 * n + 2]
    focal_stat, focal_dof = block_statistic(r[2 * n + 2 : 2 * n + 3], jnp.eye(1) - Qf @ Qf.T, focal_valid)

    imu_p, focal_p = chi2_sf(imu_stat, imu_dof), chi2_sf(focal_stat, focal_dof)
    tests = jnp.stack([dof > 0, imu_dof > 0, focal_dof > 0])
    pvals = jnp.stack([p, imu_p, focal_p])
    level = alpha / jnp.maximum(jnp.sum(tests), 1)
    passed = (dof > 0) & jnp.all(jnp.where(tests, pvals >= level, True))
    return dict(
        chi2=chi2,
        dof=dof,
        undetermined=(J.shape[1] - jnp.sum(s > s[0] * WEAK_SINGULAR)).astype(jnp.float64),
        p_value=p,
        led_stat=led_stat,
        led_dof=led_dof,
        led_p=chi2_sf(led_stat, led_dof),
        imu_stat=imu_stat,
        imu_dof=imu_dof,
        imu_p=imu_p,
        focal_stat=focal_stat,
        focal_dof=focal_dof,
        focal_p=focal_p,
        passed=passed,
    )


# ---------------------------------------------------------------- the measurement model at a pose


def project_leds(pose: Pose, obs: Observations):
    """Predicted LED centres (N, 2) px and camera-frame depths (N,) m (masked slots: depth 1)."""
    Xc = camera_points(pose.R_cw, pose.C, obs)
    return project_camera_points(Xc, pose.camera), Xc[:, 2]


def fix_residuals(pose: Pose, obs: Observations):
    """Whitened residuals (2N + 3,) at a pose: LEDs (row-major), IMU roll, pitch, focal prior
    (the measurement model's :func:`occjax.geometry.residual.residuals`)."""
    return residuals(pose.R_cw, pose.C, pose.camera, obs)


def perturb(pose: Pose, theta, estimate_focal: bool, estimate_pp: bool) -> Pose:
    """The pose moved by local parameters theta = [rotation (3) rad, centre (3) m, (log f), (cx, cy px)]."""
    R = so3_exp(theta[:3]) @ pose.R_cw
    C = pose.C + theta[3:6]
    f, cx, cy = pose.focal_px, pose.cx, pose.cy
    k = 6
    if estimate_focal:
        f = f * jnp.exp(theta[k])
        k += 1
    if estimate_pp:
        cx, cy = cx + theta[k], cy + theta[k + 1]
    return Pose(R, C, f, cx, cy, pose.distortion)


def n_params(estimate_focal: bool, estimate_pp: bool) -> int:
    return 6 + int(estimate_focal) + 2 * int(estimate_pp)


def valid_rows(obs: Observations):
    """(2N + 3,) bool: the residual rows that are observations."""
    led = jnp.repeat(obs.mask, 2)
    imu = jnp.broadcast_to(jnp.isfinite(obs.imu_sigma_rad), (2,))
    return jnp.concatenate([led, imu, jnp.isfinite(obs.focal_sigma_px)[None]])


def log_density(pose: Pose, obs: Observations):
    """Gaussian log-densities: per LED (N,) of its 2D residual in px (0 where masked), and of the
    present priors' residuals (()), each with its normalisation (roll/pitch in rad, focal in px)."""
    r = fix_residuals(pose, obs)
    n = obs.mask.shape[0]
    a, _, c = obs.cholesky()
    e2 = jnp.sum(r[: 2 * n].reshape(n, 2) ** 2, -1)
    led = jnp.where(obs.mask, -0.5 * e2 - jnp.log(2 * jnp.pi) - jnp.log(a * c), 0.0)
    has_imu, has_f = jnp.isfinite(obs.imu_sigma_rad), jnp.isfinite(obs.focal_sigma_px)
    ls = lambda s: jnp.log(jnp.where(jnp.isfinite(s), s, 1.0))
    imu = jnp.where(
        has_imu, -0.5 * jnp.sum(r[2 * n : 2 * n + 2] ** 2) - jnp.log(2 * jnp.pi) - 2 * ls(obs.imu_sigma_rad), 0.0
    )
    foc = jnp.where(has_f, -0.5 * r[2 * n + 2] ** 2 - 0.5 * jnp.log(2 * jnp.pi) - ls(obs.focal_sigma_px), 0.0)
    return led, imu + foc


def check_fix(
    pose: Pose, obs: Observations, estimate_focal: bool = False, estimate_pp: bool = False, alpha: float = ALPHA
) -> FixCheck:
    """Model check of one fix (a least-squares solution of ``obs``; see the module docstring).

    pose: the solution; obs: the frame's observations with the noise the solver assumed;
    estimate_focal / estimate_pp: which intrinsics were free (they count as parameters)."""
    fn = lambda th: fix_residuals(perturb(pose, th, estimate_focal, estimate_pp), obs)
    k = n_params(estimate_focal, estimate_pp)
    th0 = jnp.zeros(k)
    r = fn(th0)
    J = jax.jacfwd(fn)(th0)
    n = obs.mask.shape[0]
    st = check_residuals(r, J, valid_rows(obs), n, alpha)
    uv, _ = project_leds(pose, obs)
    res_px = jnp.where(obs.mask, jnp.linalg.norm(uv - obs.uv_px, axis=-1), 0.0)
    led_ll, prior_ll = log_density(pose, obs)
    roll, pitch, _ = R_wc_to_attitude(pose.R_cw.T)
    return FixCheck(
        led_residual_px=res_px,
        led_loglik=led_ll,
        imu_residual_rad=wrap_angle(jnp.stack([roll, pitch]) - obs.imu_rp_rad),
        prior_loglik=prior_ll,
        **st,
    )


# exported_jit: traced once per machine, not per process (occjax.compiled)
@exported_jit(
    static_argnames=("estimate_focal", "estimate_pp", "alpha"), name="geometry.check_batch", fast_compile=True
)
def check_batch(pose: Pose, obs: Observations, estimate_focal=False, estimate_pp=False, alpha=ALPHA) -> FixCheck:
    """:func:`check_fix` over a leading batch axis of ``pose`` and ``obs``."""
    axes = Pose(0, 0, 0, 0, 0, None)  # one lens for the batch
    return jax.vmap(lambda p, o: check_fix(p, o, estimate_focal, estimate_pp, alpha), in_axes=(axes, 0))(pose, obs)


# ---------------------------------------------------------------- a pose for a position-only fix


def attitude_given_position(C, focal_px, cx, cy, obs: Observations, steps: int = 10, distortion=NoDistortion()):
    """World->camera rotation (3, 3) that best explains ``obs`` for a camera at ``C`` (m).

    For fixes that give a position only (the paper's pipeline): Kabsch on the LED rays (camera
    rays K^-1 u against world directions L - C), then Gauss-Newton on the whitened LED and IMU
    residuals over the rotation alone (the focal length and principal point are held)."""
    w = obs.mask.astype(jnp.float64)
    b = jnp.concatenate(
        [normalised_rays(obs.uv_px, pinhole(focal_px, cx, cy, distortion=distortion)), w[:, None] * 0 + 1], -1
    )
    b = b / jnp.linalg.norm(b, axis=-1, keepdims=True)
    a = obs.leds_m - C
    a = a / jnp.maximum(jnp.linalg.norm(a, axis=-1, keepdims=True), 1e-12)
    Hm = jnp.einsum("n,ni,nj->ij", w, b, a)
    U, _, Vt = jnp.linalg.svd(Hm)
    d = jnp.sign(jnp.linalg.det(U @ Vt))
    R0 = U @ jnp.diag(jnp.array([1.0, 1.0, 1.0]).at[2].set(d)) @ Vt
    R0 = jnp.where(jnp.all(jnp.isfinite(R0)), R0, jnp.eye(3))

    def fn(th, R):
        return fix_residuals(Pose(so3_exp(th) @ R, C, focal_px, cx, cy, distortion), obs)

    def body(_, R):
        z = jnp.zeros(3)
        r = fn(z, R)
        J = jax.jacfwd(fn)(z, R)
        step = jnp.linalg.lstsq(J, -r)[0]
        R_new = so3_exp(step) @ R
        better = jnp.sum(fn(z, R_new) ** 2) <= jnp.sum(r**2)
        return jnp.where(better & jnp.all(jnp.isfinite(R_new)), R_new, R)

    return jax.lax.fori_loop(0, steps, body, R0)


@exported_jit(name="geometry.check.attitudes", fast_compile=True)
def _attitudes(C, f, cx, cy, obs, distortion):
    return jax.vmap(lambda *a: attitude_given_position(*a, distortion=distortion))(C, f, cx, cy, obs)


CHUNK = 64
"""Fixes are checked in chunks of this many (one compiled shape per LED bucket)."""


def observations(points, world, mask, cov_px, imu_rp, imu_sigma, focal_prior=None) -> Observations:
    """:class:`Observations` for F frames from numpy arrays: points (F, N, 2), world (F, N, 3),
    mask (F, N), cov_px (F, N, 2, 2) (or a scalar pixel sigma), imu_rp (F, 2), imu_sigma (F,)
    (inf: no IMU), focal_prior (mean, sigma) or None."""
    points = np.asarray(points, float)
    F, N = points.shape[:2]
    cov = np.asarray(cov_px, float)
    if cov.ndim == 0:
        cov = np.broadcast_to(float(cov) ** 2 * np.eye(2), (F, N, 2, 2))
    cov = np.where(np.asarray(mask)[..., None, None], cov, np.eye(2))
    fm, fs = (0.0, np.inf) if focal_prior is None else (float(focal_prior[0]), float(focal_prior[1]))
    return Observations(
        uv_px=points,
        cov_px=np.ascontiguousarray(cov),
        leds_m=np.asarray(world, float),
        mask=np.asarray(mask, bool),
        imu_rp_rad=np.asarray(imu_rp, float),
        imu_sigma_rad=np.asarray(imu_sigma, float),
        focal_prior_px=np.full(F, fm),
        focal_sigma_px=np.full(F, fs),
    )


def _chunk(arrays, s, e):
    """Rows s:e of each array, padded to :data:`CHUNK` rows (filler 1, False; identity covariances)."""
    out = []
    for a in arrays:
        a = np.asarray(a)
        out.append(pad_axis0(a[s:e], CHUNK, False if a.dtype == bool else 1.0))
    return out


def _chunk_obs(obs: Observations, s, e) -> Observations:
    o = jax.tree_util.tree_map(lambda a: _chunk([a], s, e)[0], obs)
    return eqx.tree_at(lambda x: x.cov_px, o, np.where(o.mask[..., None, None], o.cov_px, np.eye(2)))


def _finite_fixes(position, rvec, focal_px, cx, cy):
    position = np.asarray(position, float)
    F = position.shape[0]
    bc = lambda x: np.broadcast_to(np.asarray(x, float), (F,)).copy()
    focal_px, cx, cy = bc(focal_px), bc(cx), bc(cy)
    finite = np.all(np.isfinite(position), 1) & np.isfinite(focal_px)
    if rvec is not None:
        finite &= np.all(np.isfinite(rvec), 1)
        rvec = np.where(finite[:, None], rvec, 0.0)
    return np.where(finite[:, None], position, 0.0), rvec, np.where(finite, focal_px, 1.0), cx, cy, finite


def check_solutions(
    position, rvec, focal_px, cx, cy, obs: Observations, estimate_focal=False, alpha=ALPHA, distortion=NoDistortion()
):
    """Check F fixes (numpy in, numpy out): position (F, 3) m, rvec (F, 3) world->camera or None
    (position-only fixes: the attitude is fitted, :func:`attitude_given_position`), focal_px, cx,
    cy (F,) px; distortion: the lens the solver modelled. Frames with a non-finite position get a
    failing check. Returns (FixCheck of numpy arrays, R_cw (F, 3, 3))."""
    pos, rvec, fpx, cx, cy, finite = _finite_fixes(position, rvec, focal_px, cx, cy)
    F = pos.shape[0]
    outs, Rs = [], []
    for s in range(0, F, CHUNK):
        e = min(F, s + CHUNK)
        o = _chunk_obs(obs, s, e)
        C, f, x0, y0 = _chunk((pos, fpx, cx, cy), s, e)
        if rvec is None:
            R = _attitudes(C, f, x0, y0, o, distortion)
        else:
            R = _rotations(_chunk([rvec], s, e)[0])
        chk = check_batch(Pose(R, C, f, x0, y0, distortion), o, estimate_focal=estimate_focal, alpha=alpha)
        outs.append(jax.tree_util.tree_map(lambda a, n=e - s: np.asarray(a)[:n], chk))
        Rs.append(np.asarray(R)[: e - s])
    chk = jax.tree_util.tree_map(lambda *a: np.concatenate(a), *outs)
    chk = eqx.tree_at(lambda c: c.passed, chk, chk.passed & finite)
    return chk, np.concatenate(Rs)


@exported_jit(name="geometry.check.rotations", fast_compile=True)
def _rotations(rvec):
    return so3_exp(rvec)


@exported_jit(name="geometry.check.led_loglik_batch", fast_compile=True)
def _led_loglik_batch(pose, obs):
    return jax.vmap(lambda p, o: log_density(p, o)[0], in_axes=(Pose(0, 0, 0, 0, 0, None), 0))(pose, obs)


def led_loglik_at(position, R_cw, focal_px, cx, cy, obs: Observations, distortion=NoDistortion()):
    """(F, N) Gaussian log-density of each LED of ``obs`` at the given poses (R_cw (F, 3, 3));
    -inf for a non-finite pose, 0 where masked."""
    pos, _, fpx, cx, cy, finite = _finite_fixes(position, None, focal_px, cx, cy)
    R_cw = np.where(finite[:, None, None], R_cw, np.eye(3))
    out = []
    for s in range(0, pos.shape[0], CHUNK):
        e = min(pos.shape[0], s + CHUNK)
        C, R, f, x0, y0 = _chunk((pos, R_cw, fpx, cx, cy), s, e)
        R = np.where(np.arange(CHUNK)[:, None, None] < e - s, R, np.eye(3))
        out.append(np.asarray(_led_loglik_batch(Pose(R, C, f, x0, y0, distortion), _chunk_obs(obs, s, e)))[: e - s])
    ll = np.concatenate(out) if out else np.zeros((0,) + np.shape(obs.mask)[1:])
    return np.where(finite[:, None] | ~np.asarray(obs.mask), ll, -np.inf)


def chi2_median(dof):
    """Median of chi-square(dof) (dof > 0), by bisection on :func:`chi2_sf`. (F,) -> (F,)."""
    dof = np.asarray(dof, float)
    lo, hi = np.zeros_like(dof), dof + 10.0 * np.sqrt(2.0 * dof) + 10.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        above = scipy.special.gammaincc(dof / 2.0, mid / 2.0) > 0.5  # chi2_sf in NumPy (no eager JAX ops)
        lo, hi = np.where(above, mid, lo), np.where(above, hi, mid)
    return 0.5 * (lo + hi)


MIN_FRAMES_FOR_VARIANCE_FACTOR = 8
MAX_VARIANCE_FACTOR = 1e4
"""Beyond 100x in sigma the residuals are not a noise level but a fault most frames share (wrong
units, map, intrinsics): no scaling (the frames stay inconsistent)."""


def variance_factor(chi2, dof, alpha=ALPHA):
    """A recording's a-posteriori variance factor: (s2, p).

    chi2, dof (F,): each frame's model-check chi-square (nan / dof 0: no fix). Robust to a
    minority of faulty frames: ``s2 = median_i(chi2_i / m(dof_i))`` with ``m`` the chi-square
    median, so s2 ~ 1 when the noise model is right. It is applied (s2 > 1 returned) only when
    the residuals as a whole exceed the model: more frames above their own median than a fair
    coin gives, binomial tail p < alpha (at least MIN_FRAMES_FOR_VARIANCE_FACTOR frames). Never
    below 1: residuals smaller than the model do not shrink the reported sigma (they can come
    from a conservative pixel noise while the error is a bias the residuals do not show), nor
    above :data:`MAX_VARIANCE_FACTOR` (s2 is then returned negated: -s2, for the caller to say)."""
    chi2, dof = np.asarray(chi2, float), np.asarray(dof, float)
    ok = np.isfinite(chi2) & (dof > 0)
    n = int(ok.sum())
    if n < MIN_FRAMES_FOR_VARIANCE_FACTOR:
        return 1.0, 1.0
    med = chi2_median(dof[ok])
    s2 = float(np.median(chi2[ok] / med))
    k = int(np.sum(chi2[ok] > med))
    p = float(scipy.special.betainc(k, n - k + 1, 0.5)) if k > 0 else 1.0  # P(X >= k), X ~ Binomial(n, 1/2)
    if not (s2 > 1.0 and p < alpha):
        return 1.0, p
    return (s2 if s2 <= MAX_VARIANCE_FACTOR else -s2), p

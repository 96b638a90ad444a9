"""Is the focal length determined by a capture set? Fisher information, CRLB and a planner.

For Gaussian centre noise the Fisher information of (poses, theta) is ``J^T Sigma^-1 J`` with
the same arrow structure as the bundle's normal equations; the CRLB of theta is the inverse of
its Schur complement (:func:`occjax.calibrate.bundle.covariance`). f is weakly determined by
ceiling LEDs because a change of f is almost exactly absorbed by a change of depth (the image
of a fronto-parallel plane depends on f / depth only); tilt breaks that degeneracy (perspective
foreshortening depends on f alone). ``corr_f_depth`` near 1 is the symptom.

Functions:
- :func:`crlb` of a given capture set (poses, LED map, masks, sigma),
- :func:`check_identifiable` raises :class:`CalibrationError` with the reason and advice,
- :func:`random_capture_set` the random designs used by the planner and the studies,
- :func:`plan` the tilt / number of poses / LEDs in view needed for a requested accuracy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from occjax.calibrate.bundle import covariance
from occjax.calibrate.errors import CalibrationError
from occjax.geometry import R_wc_to_attitude, pinhole, pose_from_attitude, project, so3_exp
from occjax.geometry.padding import frame_bucket, pad_axis0

_so3_exp = jax.jit(so3_exp)

DEFAULT_MAX_REL_SIGMA_F = 0.02  # refuse a capture set whose CRLB on f exceeds 2 %


@jax.jit
def _project_frames(world, rvecs, tvecs, f, cx, cy):
    """(F, L, 3) or (L, 3) world, (F, 3) poses -> (F, L, 2) px (occjax.geometry.project per frame)."""
    world = jnp.broadcast_to(world, rvecs.shape[:1] + world.shape[-2:])
    return jax.vmap(lambda X, r, t: project(X, r, t, pinhole(f, cx, cy)))(world, rvecs, tvecs)


_pose_from_attitude = jax.jit(pose_from_attitude)


@dataclass
class CRLB:
    """CRLB of a capture set. sigma_* in px; rel_sigma_f = sigma_f / f; corr_f_depth: per frame."""

    focal_px: float
    sigma_focal_px: float
    rel_sigma_f: float
    sigma_cx: float
    sigma_cy: float
    cov_theta: np.ndarray
    corr_f_depth: np.ndarray
    depth_m: np.ndarray
    tilt_deg: np.ndarray
    n_frames: int
    n_points: int

    @property
    def max_abs_corr_f_depth(self) -> float:
        return float(np.max(np.abs(self.corr_f_depth))) if self.corr_f_depth.size else math.nan

    def as_dict(self) -> dict:
        return dict(
            focal_px=self.focal_px,
            sigma_focal_px=self.sigma_focal_px,
            rel_sigma_f=self.rel_sigma_f,
            sigma_cx=self.sigma_cx,
            sigma_cy=self.sigma_cy,
            max_abs_corr_f_depth=self.max_abs_corr_f_depth,
            tilt_deg_rms=float(np.sqrt(np.mean(self.tilt_deg**2))) if self.tilt_deg.size else math.nan,
            depth_m_range=[float(self.depth_m.min()), float(self.depth_m.max())] if self.depth_m.size else None,
            n_frames=self.n_frames,
            n_points=self.n_points,
        )


def _sanitize(x):
    x = float(x)
    return x if math.isfinite(x) else math.inf


def crlb(
    world,
    rvecs,
    tvecs,
    mask,
    focal_px,
    cx=0.0,
    cy=0.0,
    sigma_px=0.3,
    fit_principal_point=False,
    imu_sigma_rad=None,
    imu_g=None,
    imu_w=None,
) -> CRLB:
    """CRLB of (f, cx, cy) for a capture set. world (F, L, 3) or (L, 3) m; rvecs, tvecs (F, 3);
    mask (F, L) bool; sigma_px scalar or (F, L). Evaluated at the given poses and intrinsics.
    ``imu_sigma_rad`` (scalar): an IMU roll/pitch prior of that sigma on every frame (its value
    does not matter for the bound, only its sigma); or give the prior arrays ``imu_g, imu_w``."""

    rvecs, tvecs, mask = np.asarray(rvecs, np.float64), np.asarray(tvecs, np.float64), np.asarray(mask, bool)
    F, L = mask.shape
    world = np.broadcast_to(np.asarray(world, np.float64), (F, L, 3))
    sigma = np.broadcast_to(np.asarray(sigma_px, np.float64), (F, L))
    Fp = frame_bucket(F)
    world_p, sigma_p, mask_p = pad_axis0(world, Fp, 0.0), pad_axis0(sigma, Fp, 1.0), pad_axis0(mask, Fp, False)
    poses = pad_axis0(np.concatenate([rvecs, tvecs], 1), Fp, 0.0)
    poses[F:, 5] = 1.0  # padded frames: unused, kept finite
    theta = jnp.array([focal_px, cx, cy], jnp.float64)
    uv = jax.vmap(lambda X, p: project(X, p[:3], p[3:], pinhole(focal_px, cx, cy)))(
        jnp.asarray(world_p), jnp.asarray(poses)
    )
    free = jnp.array([1.0, 1.0, 1.0]) if fit_principal_point else jnp.array([1.0, 0.0, 0.0])
    if imu_w is None:
        imu_w = np.full(F, 0.0 if imu_sigma_rad is None else 1.0 / float(imu_sigma_rad) ** 2)
    if imu_g is None:
        imu_g = np.asarray(_so3_exp(jnp.asarray(rvecs)))[:, :, 2] if F else np.zeros((0, 3))
    c = covariance(
        jnp.asarray(poses),
        theta,
        jnp.asarray(world_p),
        uv,
        jnp.asarray(sigma_p),
        jnp.asarray(mask_p),
        free,
        g_imu=jnp.asarray(pad_axis0(np.asarray(imu_g, np.float64), Fp, 0.0)),
        w_imu=jnp.asarray(pad_axis0(np.asarray(imu_w, np.float64), Fp, 0.0)),
    )
    c = {k: (v[:F] if k in ("corr_f_depth", "depth", "sigma_depth") else v) for k, v in c.items()}
    cov = np.asarray(c["cov_theta"])
    sf = math.sqrt(cov[0, 0]) if cov[0, 0] > 0 and np.isfinite(cov[0, 0]) else math.inf
    # tilt of the optical axis from the LED-plane normal (world z)
    R_wc = np.swapaxes(np.asarray(_so3_exp(jnp.asarray(rvecs))), 1, 2)
    tilt = np.degrees(np.arccos(np.clip(np.abs(R_wc[:, 2, 2]), 0, 1)))
    return CRLB(
        focal_px=float(focal_px),
        sigma_focal_px=sf,
        rel_sigma_f=sf / float(focal_px),
        sigma_cx=_sanitize(np.sqrt(max(cov[1, 1], 0))) if fit_principal_point else 0.0,
        sigma_cy=_sanitize(np.sqrt(max(cov[2, 2], 0))) if fit_principal_point else 0.0,
        cov_theta=cov,
        corr_f_depth=np.nan_to_num(np.asarray(c["corr_f_depth"]), nan=1.0),
        depth_m=np.asarray(c["depth"]),
        tilt_deg=tilt,
        n_frames=F,
        n_points=int(mask.sum()),
    )


def advice(bound: CRLB, target_rel: float) -> str:
    """What to capture instead, from the bound's diagnosis (short, user-facing)."""
    tilt = float(np.sqrt(np.mean(bound.tilt_deg**2))) if bound.tilt_deg.size else 0.0
    dr = bound.depth_m
    span = float((dr.max() - dr.min()) / max(dr.mean(), 1e-9)) if dr.size else 0.0
    need = required_tilt_deg(target_rel, n_poses=max(bound.n_frames, 20))
    need_s = f"~{need:.0f} deg" if math.isfinite(need) else "more than 40 deg"
    few = f"only {bound.n_frames} pose(s) with >= 4 identified LEDs; " if bound.n_frames < 10 else ""
    return few + (
        f"the capture set has rms tilt {tilt:.1f} deg from the LED-plane normal and depths spanning "
        f"{100 * span:.0f}% (|corr(f, depth)| up to {bound.max_abs_corr_f_depth:.3f}): f trades off "
        f"against distance. Capture >= {max(bound.n_frames, 20)} poses tilted in roll and pitch by up "
        f"to {need_s} (random directions, LEDs kept in view, 4+ LEDs per frame), held still at each "
        f"pose; varying the distance (e.g. 1.5-3 m) helps too. See `occjax.calibrate.plan`."
    )


def check_identifiable(bound: CRLB, max_rel_sigma_f: float = DEFAULT_MAX_REL_SIGMA_F) -> CRLB:
    """Raise :class:`CalibrationError` when the CRLB on f exceeds ``max_rel_sigma_f``."""
    if not (bound.rel_sigma_f <= max_rel_sigma_f):
        rel = "unbounded" if not math.isfinite(bound.rel_sigma_f) else f"{100 * bound.rel_sigma_f:.2g}%"
        raise CalibrationError(
            f"focal length not determined by this capture set: CRLB sigma_f/f = {rel} "
            f"(limit {100 * max_rel_sigma_f:.2g}%, {bound.n_frames} frames, {bound.n_points} LED "
            f"centres). Reason: {advice(bound, max_rel_sigma_f)}"
        )
    return bound


# ---------------------------------------------------------------------------------------------
# designs and planner


def led_grid(n_side=3, spacing_m=0.5, height_m=3.0):
    """(n_side^2, 3) LEDs on a square grid centred on the world z axis at ``height_m``."""
    g = (np.arange(n_side) - (n_side - 1) / 2) * spacing_m
    return np.array([[x, y, height_m] for x in g for y in g], dtype=np.float64)


def random_capture_set(
    rng,
    n_poses=20,
    tilt_deg=25.0,
    leds=None,
    dist_m=(2.0, 2.5),
    xy_m=0.3,
    tilt_mode="rp",
    image_size=None,
    focal_px=650.0,
    cx=None,
    cy=None,
):
    """Random calibration poses under an LED map.

    Camera centre ``xy_m`` (uniform) around the map centre, vertical distance below the LED
    plane uniform in ``dist_m``, yaw uniform; ``tilt_mode="rp"``: roll and pitch each uniform in
    +-tilt_deg; ``"axis"``: a random tilt direction with magnitude uniform in +-tilt_deg.
    ``image_size=(w, h)`` masks LEDs outside the image (principal point at the centre unless
    given). Returns dict world (L, 3), rvecs (F, 3), tvecs (F, 3), mask (F, L), uv (F, L, 2),
    centres (F, 3).
    """
    leds = led_grid() if leds is None else np.asarray(leds, dtype=np.float64)
    H = float(leds[:, 2].mean())
    t = math.radians(tilt_deg)
    d = rng.uniform(*dist_m, n_poses)
    C = np.stack([rng.uniform(-xy_m, xy_m, n_poses), rng.uniform(-xy_m, xy_m, n_poses), H - d], 1)
    C[:, :2] += leds[:, :2].mean(0)
    if tilt_mode == "rp":
        roll, pitch = rng.uniform(-t, t, n_poses), rng.uniform(-t, t, n_poses)
    elif tilt_mode == "axis":
        a, m = rng.uniform(0, 2 * np.pi, n_poses), rng.uniform(-t, t, n_poses)
        roll, pitch = m * np.cos(a), m * np.sin(a)
    else:
        raise ValueError(f"tilt_mode must be 'rp' or 'axis', got {tilt_mode!r}")
    yaw = rng.uniform(0, 2 * np.pi, n_poses)
    rv, tv = _pose_from_attitude(jnp.asarray(C), jnp.asarray(roll), jnp.asarray(pitch), jnp.asarray(yaw))
    if cx is None:
        cx = 0.0 if image_size is None else (image_size[0] - 1) / 2
    if cy is None:
        cy = 0.0 if image_size is None else (image_size[1] - 1) / 2
    uv = np.asarray(_project_frames(jnp.asarray(leds), rv, tv, float(focal_px), float(cx), float(cy)))
    Xc = np.einsum("fij,lj->fli", np.asarray(_so3_exp(rv)), leds) + np.asarray(tv)[:, None]
    mask = Xc[..., 2] > 0.05
    if image_size is not None:
        w, h = image_size
        mask &= (uv[..., 0] >= 0) & (uv[..., 0] <= w - 1) & (uv[..., 1] >= 0) & (uv[..., 1] <= h - 1)
    return dict(world=leds, rvecs=np.asarray(rv), tvecs=np.asarray(tv), mask=mask, uv=uv, centres=C, cx=cx, cy=cy)


def expected_rel_sigma_f(
    tilt_deg,
    n_poses=20,
    n_side=3,
    spacing_m=0.5,
    dist_m=(2.0, 2.5),
    sigma_px=0.3,
    focal_px=650.0,
    image_size=None,
    n_designs=8,
    seed=0,
    tilt_mode="rp",
    fit_principal_point=False,
) -> float:
    """Median CRLB sigma_f / f over ``n_designs`` random capture sets of the given kind."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n_designs):
        cs = random_capture_set(
            rng,
            n_poses,
            tilt_deg,
            led_grid(n_side, spacing_m),
            dist_m,
            tilt_mode=tilt_mode,
            image_size=image_size,
            focal_px=focal_px,
        )
        b = crlb(
            cs["world"],
            cs["rvecs"],
            cs["tvecs"],
            cs["mask"],
            focal_px,
            cs["cx"],
            cs["cy"],
            sigma_px,
            fit_principal_point,
        )
        out.append(b.rel_sigma_f)
    return float(np.median(out))


def required_tilt_deg(target_rel, n_poses=20, tilts=(4, 6, 8, 10, 12, 14, 17, 20, 23, 26, 30, 35, 40), **kw):
    """Smallest tilt (deg, from the grid) whose expected CRLB meets ``target_rel``; inf if none."""
    for t in tilts:
        if expected_rel_sigma_f(t, n_poses=n_poses, n_designs=4, **kw) <= target_rel:
            return float(t)
    return math.inf


def plan(
    target_rel,
    tilts=(6, 10, 14, 20, 26, 35),
    n_poses=(10, 20, 40, 80),
    n_side=(2, 3, 4),
    sigma_px=0.3,
    focal_px=650.0,
    spacing_m=0.5,
    dist_m=(2.0, 2.5),
    image_size=None,
) -> dict:
    """Capture plan for a requested sigma_f / f.

    Returns dict with ``table`` (rows of tilt_deg, n_poses, n_leds, rel_sigma_f: expected CRLB
    over random designs), ``feasible`` (rows meeting the target) and ``recommendation`` (the
    feasible row with the fewest poses, then least tilt, then fewest LEDs; None if none).
    sigma_f falls like 1/sqrt(n_poses) and, for small tilts, roughly like 1/tilt^2.
    """
    rows = []
    for ns in n_side:
        for t in tilts:
            base = expected_rel_sigma_f(
                t,
                n_poses=20,
                n_side=ns,
                spacing_m=spacing_m,
                dist_m=dist_m,
                sigma_px=sigma_px,
                focal_px=focal_px,
                image_size=image_size,
                n_designs=4,
            )
            for n in n_poses:
                # the Fisher information adds over i.i.d. poses: sigma ~ 1/sqrt(n)
                rows.append(
                    dict(tilt_deg=float(t), n_poses=int(n), n_leds=int(ns * ns), rel_sigma_f=base * math.sqrt(20.0 / n))
                )
    feas = [r for r in rows if r["rel_sigma_f"] <= target_rel]
    rec = min(feas, key=lambda r: (r["n_poses"], r["tilt_deg"], r["n_leds"])) if feas else None
    return dict(target_rel=target_rel, table=rows, feasible=feas, recommendation=rec)


def attitude_of(rvecs):
    """(roll, pitch, yaw) arrays (rad) of world-to-camera rvecs (F, 3)."""
    R_wc = jnp.swapaxes(so3_exp(jnp.asarray(rvecs)), -1, -2)
    return tuple(np.asarray(a) for a in R_wc_to_attitude(R_wc))

"""Focal length, principal point and lens distortion from LED captures: init, robust bundle,
outlier report.

:func:`calibrate_focal` takes plain arrays (frames x LEDs): the CLI glue only has to turn
decoded LED centres + IDs into them (:func:`arrays_from_points`).

Pipeline: (1) frames with fewer than 4 LEDs are dropped; (2) init f from plane homographies
(Zhang's constraints, :mod:`occjax.calibrate.init`) or from ``f_init`` (device database), poses
from the homographies (planar map) or PnP; (3) gross-error screen: poses fitted alone with f at
its (robust) init; a frame whose median normalised residual exceeds ``gross_sigma`` (and 5x
the typical frame's) is a wrong decode and is excluded; (4) robust bundle (Huber/Cauchy IRLS);
(5) points whose normalised residual exceeds ``outlier_sigma`` are flagged; a frame with more than
``max_outlier_fraction`` flagged points, or with fewer than 4 good points, is excluded whole (a
wrong decode of the IDs typically corrupts several points of one frame); (6) a final plain
least-squares bundle on the kept points gives the estimate and its Fisher covariance (scaled by
sqrt(chi2/dof) when that exceeds 1); (7) the CRLB check refuses an undetermined capture set.
Distortion (OpenCV k1, k2, p1, p2, k3): known coefficients (``distortion``) enter the model; the
ones named in ``fit_distortion`` are estimated with the focal length (the bundle's model is the
shared camera model, :mod:`occjax.geometry.camera`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import jax.numpy as jnp
import numpy as np

from occjax.calibrate import bundle, init
from occjax.calibrate.errors import CalibrationError
from occjax.calibrate.identifiability import (
    CRLB,
    DEFAULT_MAX_REL_SIGMA_F,
    DEFAULT_MAX_SIGMA_CORNER_PX,
    check_identifiable,
    crlb,
)
from occjax.geometry.camera import DISTORTION_TERMS
from occjax.geometry.padding import frame_bucket, pad_axis0, stack_by_id


@dataclass
class FocalResult:
    """Calibration of the intrinsics. Pixels throughout; frame indices refer to the input."""

    focal_px: float
    sigma_focal_px: float
    cx: float
    cy: float
    sigma_cx: float
    sigma_cy: float
    fit_principal_point: bool
    distortion: tuple  # OpenCV (k1, k2, p1, p2, k3): estimated where fitted, else as given
    sigma_distortion: tuple  # 1-sigma of each (0 where not fitted)
    fit_distortion: tuple  # names of the fitted coefficients
    rvecs: np.ndarray  # (F, 3), NaN for excluded frames
    tvecs: np.ndarray
    frames_used: list[int]
    outlier_frames: list[int]
    outlier_points: list[tuple[int, int]]  # (frame, LED column)
    dropped_frames: list[int]  # fewer than 4 LEDs in view
    frame_rms: np.ndarray  # (F,) rms normalised residual per frame (final solution), NaN if unused
    chi2: float
    dof: int
    chi2_scale: float  # sigma inflation applied (>= 1)
    n_iter: int
    converged: bool
    f_init: float
    init_method: str
    bound: CRLB | None = None
    extra: dict = field(default_factory=dict)

    def summary(self) -> dict:
        d = dict(
            focal_px=self.focal_px,
            sigma_focal_px=self.sigma_focal_px,
            cx=self.cx,
            cy=self.cy,
            sigma_cx=self.sigma_cx,
            sigma_cy=self.sigma_cy,
            **dict(zip(DISTORTION_TERMS, self.distortion, strict=True)),
            **{f"sigma_{k}": s for k, s in zip(DISTORTION_TERMS, self.sigma_distortion, strict=True)},
            fit_distortion=list(self.fit_distortion),
            frames_used=len(self.frames_used),
            outlier_frames=self.outlier_frames,
            n_outlier_points=len(self.outlier_points),
            dropped_frames=self.dropped_frames,
            chi2=self.chi2,
            dof=self.dof,
            chi2_scale=self.chi2_scale,
            converged=self.converged,
            f_init=self.f_init,
            init_method=self.init_method,
        )
        if self.bound is not None:
            d["max_abs_corr_f_depth"] = self.bound.max_abs_corr_f_depth
            if self.fit_distortion:
                d["crlb_sigma_corner_px"] = self.bound.sigma_corner_px
        return d


def arrays_from_points(frame_points, led_positions):
    """Ragged detections -> bundle arrays.

    frame_points: list (one entry per frame) of iterables of (id, u_px, v_px[, sigma_px]);
    led_positions: dict id -> (3,) m. Unknown IDs (not in the map, or negative) are skipped; if
    an ID appears twice in a frame both are dropped (ambiguous). Returns world (L, 3), uv (F, L, 2),
    mask (F, L), sigma (F, L) (NaN where not given), ids (L,).
    """
    ids = sorted(int(i) for i in led_positions)
    sig = lambda p: float(p[3]) if len(p) > 3 and p[3] is not None and math.isfinite(float(p[3])) else math.nan
    dets = [[(int(p[0]), (float(p[1]), float(p[2]), sig(p))) for p in pts] for pts in frame_points]
    vals, _, mask, _ = stack_by_id(dets, led_positions, columns=ids, width=3)
    sigma = np.where(mask, vals[..., 2], np.nan)
    world = np.array([np.asarray(led_positions[i], dtype=np.float64) for i in ids]).reshape(len(ids), 3)
    return world, vals[..., :2], mask, sigma, np.array(ids)


def imu_prior(imu_rp, imu_sigma_rad, F):
    """Gravity prior arrays (g_imu (F, 3), w_imu (F,)) from IMU roll/pitch; zeros if none."""
    if imu_rp is None:
        return np.zeros((F, 3)), np.zeros(F)
    rp = np.asarray(imu_rp, np.float64).reshape(F, 2)
    sg = np.broadcast_to(np.asarray(0.01 if imu_sigma_rad is None else imu_sigma_rad, np.float64), (F,))
    ok = np.isfinite(sg) & (sg > 0) & np.all(np.isfinite(rp), 1)
    r, p = np.where(ok, rp[:, 0], 0.0), np.where(ok, rp[:, 1], 0.0)
    # camera-frame up vector = third row of R_wc = Ry(p) Rx(r) (yaw-free)
    g = np.stack([-np.sin(p), np.cos(p) * np.sin(r), np.cos(p) * np.cos(r)], 1)
    return np.where(ok[:, None], g, 0.0), np.where(ok, 1.0 / np.where(ok, sg, 1.0) ** 2, 0.0)


def estimate_shared_focal(
    pts,
    world,
    mask,
    *,
    cx,
    cy,
    imu_rp=None,
    imu_sigma=None,
    pixel_sigma=0.3,
    f_init=None,
    loss="huber",
    max_rel_sigma=0.05,
    distortion=None,
):
    """One focal length for a recording's frames (used by ``occjax locate --shared-focal``).

    pts (F, N, 2) px, world (F, N, 3) m, mask (F, N); imu_rp (F, 2) rad, imu_sigma (F,) rad (inf =
    no IMU row). Returns (focal_px, sigma_focal_px). Raises :class:`CalibrationError` (with the
    reason and what to capture) if fewer than 2 frames see 4+ LEDs or the CRLB of f exceeds
    ``max_rel_sigma`` (a level camera at one height cannot tell f from its distance).
    """
    r = calibrate_focal(
        world,
        pts,
        mask,
        pixel_sigma,
        cx=cx,
        cy=cy,
        f_init=f_init,
        loss=loss,
        max_rel_sigma_f=max_rel_sigma,
        imu_rp=imu_rp,
        imu_sigma_rad=imu_sigma,
        distortion=distortion,
    )
    return r.focal_px, r.sigma_focal_px


def _init(world, uv, mask, cx, cy, f_init, dist0):
    H, o, E, planarity, ok = init.homographies(world, uv, mask)
    ok = np.asarray(ok)
    planar = bool(np.all(np.asarray(planarity)[np.asarray(mask).sum(1) >= 4] < 1e-6))
    method = "given"
    if f_init is None:
        if not planar:
            raise CalibrationError(
                "the LED map is not planar: give an initial focal length (f_init / --device MODEL / --f-init)"
            )
        f_h, _ = init.focal_from_homographies(H, cx, cy, jnp.asarray(ok))
        f_h = float(f_h)
        if not math.isfinite(f_h):
            raise CalibrationError(
                "cannot initialise f from the homographies (frames nearly fronto-parallel?): give an "
                "initial focal length (--device MODEL or --f-init), and capture tilted poses"
            )
        f_init, method = f_h, "homography"
    # poses: from the homographies (batched) and from PnP (per frame, init only); keep, per
    # frame, the one with the smaller reprojection error (4-point homographies are fragile)
    rv, tv, _ = init.poses_pnp(world, uv, mask, f_init, cx, cy, dist0)
    if planar:
        rh, th = init.poses_from_homographies(H, o, E, f_init, cx, cy)
        theta = bundle.theta_vector(f_init, cx, cy, dist0)
        sig = jnp.ones(mask.shape)

        def err(r, t):
            e = bundle.residuals(jnp.concatenate([r, t], 1), theta, world, uv, sig, mask)
            return np.nan_to_num(np.asarray(jnp.sum(e**2, (1, 2))), nan=np.inf)

        use_h = err(rh, th) < err(jnp.asarray(rv), jnp.asarray(tv))
        rv = np.where(use_h[:, None], np.asarray(rh), rv)
        tv = np.where(use_h[:, None], np.asarray(th), tv)
    return float(f_init), rv, tv, method


def calibrate_focal(
    world,
    uv,
    mask,
    sigma_px=0.3,
    *,
    image_size=None,
    cx=None,
    cy=None,
    fit_principal_point=False,
    f_init=None,
    loss="huber",
    loss_k=3.0,
    outlier_sigma=5.0,
    gross_sigma=20.0,
    max_outlier_fraction=0.25,
    max_rel_sigma_f=DEFAULT_MAX_REL_SIGMA_F,
    check=True,
    max_iter=100,
    imu_rp=None,
    imu_sigma_rad=None,
    distortion=None,
    fit_distortion=(),
    max_sigma_corner_px=DEFAULT_MAX_SIGMA_CORNER_PX,
    radius_m=None,
) -> FocalResult:
    """Shared intrinsics from frames of a known LED map (see the module docstring).

    world (L, 3) or (F, L, 3) m; uv (F, L, 2) px; mask (F, L) bool; sigma_px scalar or (F, L) px
    (NaN entries take the median of the others, or 0.3). ``image_size=(w, h)`` sets the default
    principal point ((w-1)/2, (h-1)/2); ``cx, cy`` override it (and seed it when fitted).
    Raises :class:`CalibrationError` for too few usable frames or an undetermined f
    (``check=False`` skips the CRLB refusal and only reports).
    ``imu_rp`` (F, 2) roll, pitch (rad, occjax.geometry attitude convention) with ``imu_sigma_rad``
    (scalar or (F,), inf/NaN = none) adds a gravity prior on each frame's attitude (it breaks
    part of the f-depth degeneracy: a known tilt fixes the foreshortening).
    ``distortion``: OpenCV (k1, k2, p1, p2, k3) of the lens (known, or the start of the fitted
    ones); ``fit_distortion``: names of the coefficients to estimate (e.g. ``("k1", "k2")``); the
    CRLB check then also refuses a capture set that leaves the distortion at the image corner
    uncertain by more than ``max_sigma_corner_px`` (1 sigma).
    ``radius_m``: scalar, (L,) or (F, L) m, the LED discs' radii: the model then predicts the centre
    of each disc's image outline (what the decoder measures; :func:`occjax.geometry.rolling_shutter.outline_centre_px`)
    instead of the image of the LED centre (None: 0).
    """
    uv = np.asarray(uv, np.float64)
    mask = np.asarray(mask, bool).copy()
    if uv.ndim != 3 or uv.shape[2] != 2 or mask.shape != uv.shape[:2]:
        raise ValueError(f"uv must be (F, L, 2) and mask (F, L); got {uv.shape}, {mask.shape}")
    F, L = mask.shape
    world = np.broadcast_to(np.asarray(world, np.float64), (F, L, 3))
    sig = np.broadcast_to(np.asarray(sigma_px, np.float64), (F, L)).copy()
    if np.any(~np.isfinite(sig)):
        good = sig[np.isfinite(sig) & mask]
        sig[~np.isfinite(sig)] = float(np.median(good)) if good.size else 0.3
    if np.any(sig[mask] <= 0):
        raise ValueError("sigma_px must be positive")
    mask &= np.all(np.isfinite(uv), -1)
    uv = np.where(mask[..., None], uv, 0.0)
    if cx is None or cy is None:
        if image_size is None and not fit_principal_point:
            raise ValueError("give image_size=(w, h) or cx, cy (the principal point)")
        w, h = image_size if image_size is not None else (2 * np.nanmax(uv[..., 0]), 2 * np.nanmax(uv[..., 1]))
        cx = (w - 1) / 2 if cx is None else cx
        cy = (h - 1) / 2 if cy is None else cy
    dropped = [int(i) for i in np.nonzero(mask.sum(1) < 4)[0]]
    mask[dropped] = False
    use = mask.sum(1) >= 4
    if use.sum() < 2:
        raise CalibrationError(
            f"only {int(use.sum())} frame(s) with >= 4 identified LEDs (of {F}); a calibration needs "
            "many tilted poses with 4+ LEDs in view"
        )
    fit_distortion = tuple(fit_distortion or ())
    dist0 = tuple(float(v) for v in (distortion if distortion is not None else (0.0,) * 5))
    f0, rv, tv, method = _init(world, uv, mask, float(cx), float(cy), f_init, dist0)
    free = np.asarray(bundle.free_mask(fit_principal_point, fit_distortion))
    theta0 = bundle.theta_vector(f0, cx, cy, dist0)
    poses0 = jnp.asarray(np.concatenate([np.nan_to_num(rv), np.nan_to_num(tv)], 1))
    # pad the frame axis to a bucket size so repeated calls reuse the compiled solver; padded
    # frames have no observations (zero blocks, untouched by the solver)
    Fp = frame_bucket(F)
    W, UV, S, M = (jnp.asarray(pad_axis0(a, Fp, v)) for a, v in ((world, 0.0), (uv, 0.0), (sig, 1.0), (mask, False)))
    g_imu, w_imu = imu_prior(imu_rp, imu_sigma_rad, F)
    G, WI = jnp.asarray(pad_axis0(g_imu, Fp, 0.0)), jnp.asarray(pad_axis0(w_imu, Fp, 0.0))
    rad = np.zeros((F, L)) if radius_m is None else np.broadcast_to(np.nan_to_num(np.asarray(radius_m, np.float64)), (F, L))
    pri = dict(g_imu=G, w_imu=WI, radius=jnp.asarray(pad_axis0(rad, Fp, 0.0)))
    poses0 = jnp.asarray(pad_axis0(np.asarray(poses0), Fp, 0.0))

    outlier_pts: list[tuple[int, int]] = []
    outlier_frames: list[int] = []
    if loss != "linear":
        # gross-error screen: poses alone (f fixed at its robust init, Cauchy loss); a frame whose
        # median point residual is huge (wrong IDs) cannot be explained by any pose
        sol = bundle.lm_solve(
            poses0, theta0, W, UV, S, M, np.zeros(bundle.N_THETA), loss="cauchy", k=loss_k, max_iter=max_iter, **pri
        )
        e = np.sqrt(np.sum(np.asarray(sol["r"])[:F] ** 2, -1))
        med = np.array([np.median(e[i, mask[i]]) if mask[i].any() else 0.0 for i in range(F)])
        typical = np.median(med[use]) if use.any() else 0.0
        gross = use & (med > max(gross_sigma, 5.0 * typical))
        outlier_frames = [int(i) for i in np.nonzero(gross)[0]]
        mask[gross] = False
        M = jnp.asarray(pad_axis0(mask, Fp, False))
        poses0 = sol["poses"]
        sol = bundle.lm_solve(poses0, theta0, W, UV, S, M, free, loss=loss, k=loss_k, max_iter=max_iter, **pri)
        e = np.sqrt(np.sum(np.asarray(sol["r"])[:F] ** 2, -1))
        bad = (e > outlier_sigma) & mask
        n_bad, n_obs = bad.sum(1), mask.sum(1)
        frame_bad = use & ~gross & ((n_bad > max_outlier_fraction * n_obs) | (n_obs - n_bad < 4))
        outlier_frames = sorted(outlier_frames + [int(i) for i in np.nonzero(frame_bad)[0]])
        outlier_pts = [(int(i), int(j)) for i, j in zip(*np.nonzero(bad), strict=True)]
        mask = mask & ~bad
        mask[frame_bad] = False
        poses0, theta0 = sol["poses"], sol["theta"]
        M = jnp.asarray(pad_axis0(mask, Fp, False))
        if mask.sum(1).astype(bool).sum() < 2:
            raise CalibrationError("after removing outliers fewer than 2 frames remain")
    sol = bundle.lm_solve(poses0, theta0, W, UV, S, M, free, loss="linear", max_iter=max_iter, **pri)
    poses, theta = sol["poses"], sol["theta"]
    used = mask.sum(1) >= 4
    r = np.asarray(sol["r"])[:F]
    chi2 = float(np.sum(r**2))
    n_par = 6 * int(used.sum()) + int(free.sum())
    dof = max(int(2 * mask.sum()) - n_par, 1)
    scale = max(1.0, math.sqrt(chi2 / dof))
    cov = bundle.covariance(poses, theta, W, UV, S, M, free, R=sol["R"], **pri)
    C = np.asarray(cov["cov_theta"]) * scale**2
    theta = np.asarray(theta)
    poses = np.asarray(poses)[:F]
    rv_out = np.where(used[:, None], poses[:, :3], np.nan)
    tv_out = np.where(used[:, None], poses[:, 3:], np.nan)
    with np.errstate(invalid="ignore", divide="ignore"):
        frame_rms = np.where(used, np.sqrt(np.sum(r**2, (1, 2)) / np.maximum(2 * mask.sum(1), 1)), np.nan)
    bound = crlb(
        world[used],
        rv_out[used],
        tv_out[used],
        mask[used],
        float(theta[0]),
        float(theta[1]),
        float(theta[2]),
        sig[used],
        fit_principal_point,
        imu_g=g_imu[used],
        imu_w=w_imu[used],
        distortion=tuple(float(v) for v in theta[3:]),
        fit_distortion=fit_distortion,
        image_size=image_size,
    )
    sd = np.sqrt(np.clip(np.diag(C)[3:], 0.0, None))
    res = FocalResult(
        focal_px=float(theta[0]),
        sigma_focal_px=float(math.sqrt(max(C[0, 0], 0.0))) if np.isfinite(C[0, 0]) else math.inf,
        cx=float(theta[1]),
        cy=float(theta[2]),
        sigma_cx=float(math.sqrt(max(C[1, 1], 0.0))),
        sigma_cy=float(math.sqrt(max(C[2, 2], 0.0))),
        fit_principal_point=bool(fit_principal_point),
        distortion=tuple(float(v) for v in theta[3:]),
        sigma_distortion=tuple(float(v) for v in sd),
        fit_distortion=fit_distortion,
        rvecs=rv_out,
        tvecs=tv_out,
        frames_used=[int(i) for i in np.nonzero(used)[0]],
        outlier_frames=outlier_frames,
        outlier_points=outlier_pts,
        dropped_frames=dropped,
        frame_rms=frame_rms,
        chi2=chi2,
        dof=dof,
        chi2_scale=scale,
        n_iter=int(sol["n_iter"]),
        converged=bool(sol["converged"]),
        f_init=f0,
        init_method=method,
        bound=bound,
    )
    if check:
        try:
            check_identifiable(bound, max_rel_sigma_f, max_sigma_corner_px)
        except CalibrationError as exc:
            exc.result = res
            raise
    return res

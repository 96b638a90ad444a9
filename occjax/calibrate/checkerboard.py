"""Checkerboard calibration with OpenCV, the reference users trust, plus a small renderer.

:func:`render_checkerboard` draws a planar board seen by the pinhole camera of
:mod:`occjax.geometry` (board frame: x along the columns, y along the rows, z = 0; pose ``rvec,
tvec`` board-to-camera): every pixel is supersampled ``ss x ss`` times, each sample mapped to the
board plane by the inverse homography ``(K [r1 r2 t])^-1`` and coloured by the square it lands
in, so edges are anti-aliased by area. :func:`calibrate_checkerboard` runs
``cv2.findChessboardCorners`` + ``cv2.cornerSubPix`` + ``cv2.calibrateCameraExtended`` with the
same model as the LED path (square pixels fx = fy, no distortion, principal point fixed unless
asked) and returns f with OpenCV's 1-sigma (from the Jacobian scaled by the reprojection rms).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from occjax.calibrate.errors import CalibrationError


def board_corners(pattern=(9, 6), square_m=0.04) -> np.ndarray:
    """Inner corners (cols * rows, 3) in the board frame (m), row-major as OpenCV reports them."""
    cols, rows = pattern
    g = np.stack(np.meshgrid(np.arange(cols), np.arange(rows)), -1).reshape(-1, 2) * square_m
    return np.concatenate([g, np.zeros((len(g), 1))], 1).astype(np.float64)


def render_checkerboard(
    rvec,
    tvec,
    focal_px,
    cx,
    cy,
    size=(800, 600),
    pattern=(9, 6),
    square_m=0.04,
    ss=4,
    dark=30.0,
    light=220.0,
    background=128.0,
    noise_dn=1.0,
    rng=None,
) -> np.ndarray:
    """uint8 (h, w) image of a board with ``pattern`` inner corners (so (cols+1) x (rows+1) squares,
    plus a one-square white margin), corner (0, 0) at the board origin."""
    w, h = size
    R, _ = cv2.Rodrigues(np.asarray(rvec, np.float64).reshape(3, 1))
    K = np.array([[focal_px, 0, cx], [0, focal_px, cy], [0, 0, 1.0]])
    t = np.asarray(tvec, np.float64).ravel()
    H = K @ np.column_stack([R[:, 0], R[:, 1], t])
    Hinv = np.linalg.inv(H)
    off = (np.arange(ss) + 0.5) / ss - 0.5
    acc = np.zeros((h, w))
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    cols, rows = pattern
    for dv in off:
        for du in off:
            p = np.stack([u + du, v + dv, np.ones_like(u)], -1) @ Hinv.T
            z = p[..., 2]
            X, Y = p[..., 0] / z, p[..., 1] / z
            i, j = np.floor(X / square_m) + 1, np.floor(Y / square_m) + 1  # square index, corner 0 at (1, 1)
            on_board = (i >= 0) & (i <= cols) & (j >= 0) & (j <= rows)
            in_margin = (i >= -1) & (i <= cols + 1) & (j >= -1) & (j <= rows + 1)
            val = np.where(on_board, np.where((i + j) % 2 == 0, dark, light), np.where(in_margin, light, background))
            # samples whose ray hits the plane behind the camera see the background
            front = R[2, 0] * X + R[2, 1] * Y + t[2] > 0
            acc += np.where(front, val, background)
    img = acc / (ss * ss)
    if noise_dn:
        rng = rng if rng is not None else np.random.default_rng(0)
        img = img + rng.normal(0, noise_dn, img.shape)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


@dataclass
class CheckerboardResult:
    focal_px: float
    sigma_focal_px: float
    cx: float
    cy: float
    sigma_cx: float
    sigma_cy: float
    rms_px: float
    views_used: list[int]
    views_rejected: list[int]
    rvecs: np.ndarray
    tvecs: np.ndarray


def find_corners(img, pattern=(9, 6)):
    """Sub-pixel inner corners (N, 2) px, or None if the board is not found."""
    gray = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    ok, c = cv2.findChessboardCorners(gray, pattern, cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not ok:
        return None
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4)
    c = cv2.cornerSubPix(gray, c, (5, 5), (-1, -1), crit)
    return c.reshape(-1, 2).astype(np.float64)


def calibrate_checkerboard(
    images, pattern=(9, 6), square_m=0.04, *, image_size=None, fit_principal_point=False, f_init=None
) -> CheckerboardResult:
    """OpenCV calibration from board images (same model as the LED path, see module docstring)."""
    obj = board_corners(pattern, square_m).astype(np.float32)
    objs, imgs, used, rejected = [], [], [], []
    size = image_size
    for k, img in enumerate(images):
        size = size or (img.shape[1], img.shape[0])
        c = find_corners(img, pattern)
        if c is None:
            rejected.append(k)
            continue
        objs.append(obj)
        imgs.append(c.astype(np.float32).reshape(-1, 1, 2))
        used.append(k)
    if len(objs) < 3:
        raise CalibrationError(f"checkerboard found in only {len(objs)} image(s) (need >= 3, rejected {rejected})")
    w, h = size
    f0 = f_init or 0.8 * max(w, h)
    K = np.array([[f0, 0, (w - 1) / 2], [0, f0, (h - 1) / 2], [0, 0, 1.0]])
    flags = (
        cv2.CALIB_USE_INTRINSIC_GUESS
        | cv2.CALIB_FIX_ASPECT_RATIO
        | cv2.CALIB_ZERO_TANGENT_DIST
        | cv2.CALIB_FIX_K1
        | cv2.CALIB_FIX_K2
        | cv2.CALIB_FIX_K3
    )
    if not fit_principal_point:
        flags |= cv2.CALIB_FIX_PRINCIPAL_POINT
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 200, 1e-12)
    rms, K, _, rv, tv, sd_int, _, _ = cv2.calibrateCameraExtended(
        objs, imgs, (w, h), K, np.zeros(5), flags=flags, criteria=crit
    )
    sd = np.asarray(sd_int).ravel()
    # with CALIB_FIX_ASPECT_RATIO OpenCV reports the focal sigma in the fy slot (fx's is 0)
    sig_f = float(sd[0]) if sd[0] > 0 else float(sd[1])
    return CheckerboardResult(
        focal_px=float(K[0, 0]),
        sigma_focal_px=sig_f,
        cx=float(K[0, 2]),
        cy=float(K[1, 2]),
        sigma_cx=float(sd[2]) if fit_principal_point else 0.0,
        sigma_cy=float(sd[3]) if fit_principal_point else 0.0,
        rms_px=float(rms),
        views_used=used,
        views_rejected=rejected,
        rvecs=np.array([r.ravel() for r in rv]),
        tvecs=np.array([t.ravel() for t in tv]),
    )


def random_board_poses(rng, n=12, tilt_deg=30.0, dist_m=(0.45, 0.7), pattern=(9, 6), square_m=0.04):
    """Board poses (rvecs, tvecs) board-to-camera: board centred on the optical axis +- a few cm,
    tilted about a random in-plane axis by up to ``tilt_deg``, rotated in-plane at random."""
    cols, rows = pattern
    centre = np.array([(cols - 1) * square_m / 2, (rows - 1) * square_m / 2, 0.0])
    rvs, tvs = [], []
    for _ in range(n):
        a = rng.uniform(0, 2 * np.pi)
        tilt = math.radians(rng.uniform(-tilt_deg, tilt_deg))
        R_tilt, _ = cv2.Rodrigues(np.array([math.cos(a), math.sin(a), 0.0]) * tilt)
        R_spin, _ = cv2.Rodrigues(np.array([0, 0, rng.uniform(-0.3, 0.3)]))
        R = R_tilt @ R_spin
        d = rng.uniform(*dist_m)
        t = np.array([rng.uniform(-0.03, 0.03), rng.uniform(-0.03, 0.03), d]) - R @ centre
        rvs.append(cv2.Rodrigues(R)[0].ravel())
        tvs.append(t)
    return np.array(rvs), np.array(tvs)

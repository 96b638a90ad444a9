"""A phone-like lens scene for tests and studies of distortion in the solvers, made with OpenCV
(``cv2.undistortPoints``, ``cv2.projectPoints``), not with :mod:`occjax.geometry.camera`.

Camera: 4000 x 3000 px, f = 3000 px (67 deg horizontal field of view), principal point at the
centre, OpenCV k1 = -0.1 (barrel: the image corner, r = 0.83 in normalised units, moves 6.9 %
inwards, ~170 px). LEDs on a ceiling at z = 3 m, the camera at z = 1 m, imaged on a jittered 3 x 3
grid reaching 90 % of the half-diagonal (corners first).
"""

from __future__ import annotations

import cv2
import numpy as np

from occjax.geometry.rotation import pose_from_attitude, so3_exp

W, H, F = 4000, 3000, 3000.0
CX, CY = (W - 1) / 2, (H - 1) / 2
LENS = (-0.1, 0.0, 0.0, 0.0, 0.0)  # OpenCV (k1, k2, p1, p2, k3)
K = np.array([[F, 0.0, CX], [0.0, F, CY], [0.0, 0.0, 1.0]])
GRID_ORDER = [0, 8, 2, 6, 4, 1, 7, 3, 5]  # 3 x 3 grid cells: corners, centre, edges
CAMERA_CENTRE = np.array([0.05, -0.1, 1.0])


def lens_scene(n: int, tilt_rad: float, seed: int, lens=LENS) -> dict:
    """One pose seeing ``n`` (<= 9) LEDs through ``lens``: leds (n, 3) m, uv (n, 2) px (noise-free),
    C (3,) m, rvec, tvec (3,) world->camera, rp (roll, pitch) rad; tilt of magnitude ``tilt_rad``
    in a random direction, random yaw."""
    rng = np.random.default_rng(seed)
    C = CAMERA_CENTRE
    ang = rng.uniform(0, 2 * np.pi)
    roll, pitch, yaw = tilt_rad * np.cos(ang), tilt_rad * np.sin(ang), rng.uniform(-np.pi, np.pi)
    rv, tv = (np.asarray(v) for v in pose_from_attitude(C, roll, pitch, yaw))
    g = np.array([[x, y] for x in (-1, 0, 1) for y in (-1, 0, 1)], float)[GRID_ORDER[:n]]
    uv_t = np.c_[CX + g[:, 0] * 0.9 * CX, CY + g[:, 1] * 0.9 * CY] + rng.normal(0, 20, (n, 2))
    dist = np.asarray(lens, np.float64)
    rays = cv2.undistortPoints(uv_t.reshape(-1, 1, 2), K, dist, criteria=(3, 50, 1e-14))[:, 0]
    d = np.c_[rays, np.ones(n)] @ np.asarray(so3_exp(rv))  # camera -> world directions (R_wc = R_cw^T)
    leds = C + d * ((3.0 - C[2]) / d[:, 2])[:, None]
    uv = cv2.projectPoints(leds, rv, tv, K, dist)[0][:, 0]
    return dict(leds=leds, uv=uv, C=C, rvec=rv, tvec=tv, rp=(roll, pitch))

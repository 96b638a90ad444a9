"""A small rolling-shutter walk scene with known truth (tests and studies of the per-frame motion
model): an 800x600 camera (f 650 px) under five ceiling LEDs, each LED imaged at the pose of its
own row time, projected by OpenCV (independent of occjax's camera model)."""

from __future__ import annotations

import numpy as np

ROW_S, EXP_S, FPS = 40e-6, 1e-4, 20.0  # row time (s), exposure (s), frame rate (1/s)
F_PX, CX, CY, W, H = 650.0, 399.5, 299.5, 800, 600
LEDS = np.array([[-0.6, -0.5, 3.0], [0.7, -0.4, 3.0], [-0.5, 0.6, 3.0], [0.6, 0.5, 3.0], [0.05, 0.1, 3.0]])  # m


def project(R, C, P):
    """(2,) px: world point P (3,) m seen by the camera R world->camera (3, 3) at C (3,) m."""
    import cv2

    rvec, _ = cv2.Rodrigues(R)
    K = np.array([[F_PX, 0, CX], [0, F_PX, CY], [0, 0, 1.0]])
    uv, _ = cv2.projectPoints(P[None], rvec, -R @ C, K, np.zeros(5))
    return uv.reshape(2)


def rolling_shutter_render(R, C, t, leds=LEDS):
    """(n - 1, N, 2) px: frames 0..n-2 of the frame-start poses R (n, 3, 3), C (n, 3) m at times
    t (n,) s, each of the N ``leds`` imaged at the pose of its own row time (Slerp / linear between
    frame i and i + 1, the time solved by fixed-point iteration); noise-free."""
    from scipy.spatial.transform import Rotation, Slerp

    n = len(t) - 1
    uv = np.zeros((n, len(leds), 2))
    for i in range(n):
        slerp = Slerp([0.0, 1.0], Rotation.from_matrix(R[i : i + 2]))
        for j, P in enumerate(leds):
            u = project(R[i], C[i], P)
            for _ in range(30):
                s = (max(u[1], 0.0) * ROW_S + 0.5 * EXP_S) / (t[i + 1] - t[i])
                u = project(slerp([s]).as_matrix()[0], C[i] + s * (C[i + 1] - C[i]), P)
            uv[i, j] = u
    return uv

"""Rolling-shutter observation model: each LED centre is imaged at the pose of its own time.

A rolling shutter exposes line ``l`` (a row, or a column when ``readout_axis == "cols"``) from
``t_frame + l * row_time_s`` for ``exposure_s``; an LED whose centre lies on line ``l`` is imaged
at the mid-exposure time ``t = t_frame + tau``, ``tau = l * row_time_s + exposure_s / 2``
(:func:`led_times`). Frame ``i``'s pose ``(R_i, C_i)`` (world->camera rotation, camera centre) is
the pose at ``t_frame``, the start of its read-out (the time of ``imu.csv`` and ``truth.csv``).

The pose at ``t_frame + tau`` comes from a neighbouring frame ``n`` (the next one, or the previous
one for the last frame of a run) by geodesic interpolation, ``s = tau / (t_n - t_i)``:

    C(tau) = C_i + s (C_n - C_i)
    R(tau) = exp(-[s phi + omega tau]) R_i,     phi = log(R_i R_n^T)

(``phi``: the rotation from frame n to frame i in camera-i axes; a gyroscope's angular velocity
``omega`` (camera axes, rad/s, ``R_wc' = R_wc [omega]``) replaces ``s phi`` when the recording has
one). This is the piecewise-linear continuous-time trajectory of rolling-shutter bundle
adjustment (Hedborg et al., CVPR 2012): exact for motion at constant velocity between frames,
and for the simulator, which interpolates its poses the same way. The image moves at

    du/dtau = d pi / dX_c (-w x X_c - R v),   w = phi / (t_n - t_i) + omega,  v = (C_n - C_i) / (t_n - t_i)

(:func:`image_velocity`; tested against finite differences and against the simulator's rendered
centres). Derivation and measured effect: docs/recording-model.md.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from occjax.geometry.rotation import skew, so3_exp, so3_log


def led_times(uv_px, readout_axis: str, row_time_s: float, exposure_s: float | None):
    """Mid-exposure time of each LED centre after its frame's start, ``tau`` (..., N) s.

    uv_px (..., N, 2): the measured centres (the line is v for "rows", u for "cols")."""
    if readout_axis not in ("rows", "cols"):
        raise ValueError(f"readout_axis must be 'rows' or 'cols', got {readout_axis!r}")
    line = np.asarray(uv_px, float)[..., 1 if readout_axis == "rows" else 0]
    return np.maximum(line, 0.0) * float(row_time_s) + 0.5 * float(exposure_s or 0.0)


def neighbours(t_s, usable, max_gap_s):
    """Interpolation partner of each frame: the next frame when it is usable and within
    ``max_gap_s`` after, else the previous one under the same rule, else none.

    t_s (F,) frame start times (sorted), usable (F,) bool. Returns (neighbour (F,) int: the frame
    itself where there is none, dt (F,) s: t_n - t_i, negative for the previous frame, inf where
    there is none)."""
    t = np.asarray(t_s, float)
    ok = np.asarray(usable, bool)
    F = t.size
    nb = np.arange(F)
    dt = np.full(F, np.inf)
    for i in range(F):  # F scalar tests, no numerics
        if not ok[i]:
            continue
        if i + 1 < F and ok[i + 1] and 0 < t[i + 1] - t[i] <= max_gap_s:
            nb[i], dt[i] = i + 1, t[i + 1] - t[i]
        elif i > 0 and ok[i - 1] and 0 < t[i] - t[i - 1] <= max_gap_s:
            nb[i], dt[i] = i - 1, t[i - 1] - t[i]
    return nb, dt


def pose_at(R_i, C_i, R_n, C_n, s_pos, s_rot, tau, omega):
    """Poses at the LEDs' times: R (N, 3, 3), C (N, 3).

    R_i, R_n (3, 3) world->camera of the frame and its neighbour; C_i, C_n (3,) m; s_pos, s_rot
    (N,) the interpolation fraction tau / (t_n - t_i) of the position and of the rotation (0:
    no neighbour; s_rot = 0 when a gyroscope gives the rotation); tau (N,) s; omega (3,) rad/s
    camera-axes angular velocity of a gyroscope (0 without one)."""
    phi = so3_log(R_i @ R_n.T)
    a = s_rot[:, None] * phi + tau[:, None] * omega
    R = so3_exp(-a) @ R_i
    C = C_i + s_pos[:, None] * (C_n - C_i)
    return R, C


def image_velocity(R, C, leds_m, focal_px, w, v):
    """d(u, v)/dt (N, 2) px/s of LEDs seen from pose (R (3, 3), C (3,)) moving with angular
    velocity ``w`` (3,) rad/s (camera axes, ``R' = -[w] R``) and velocity ``v`` (3,) m/s.

    ``X_c = R (L - C)``; ``X_c' = -w x X_c - R v``; ``u = f X / Z + c``, so
    ``u' = f (X' Z - X Z') / Z^2`` and the same for v."""
    Xc = (leds_m - C) @ R.T
    dX = -(Xc @ skew(w).T) - R @ v
    z = Xc[:, 2:3]
    return focal_px * (dX[:, :2] * z - Xc[:, :2] * dX[:, 2:3]) / (z * z)


def outline_centre_points(Xc, R, radius_m, normal_w=(0.0, 0.0, -1.0)):
    """Camera-frame points (N, 3) whose projections are the centres of the LED discs' image outlines.

    A disc (centre X_c (N, 3) camera frame m, radius r (N,) m, unit normal n = R n_w) images as an
    ellipse whose centre is not the image of the disc centre (the perspective offset): with the
    plane's homography H = [e1 e2 X_c] and the circle's conic diag(1, 1, -r^2), the ellipse centre
    (pole of the line at infinity, C^-1 e_3 = H diag(1, 1, -1/r^2) H^T e_3) is the image of

        Q = X_c - (r^2 / Z_c) (e_z - n n_z).

    0 radius: Q = X_c. Tested against the simulator's rendered rim-ellipse centres."""
    n = (
        R @ jnp.asarray(normal_w, jnp.float64)
        if R.ndim == 2
        else jnp.einsum("nij,j->ni", R, jnp.asarray(normal_w, jnp.float64))
    )
    n = jnp.broadcast_to(n, Xc.shape)
    z = Xc[:, 2]
    zs = jnp.where(jnp.abs(z) < 1e-9, 1e-9, z)
    ez = jnp.zeros_like(Xc).at[:, 2].set(1.0)
    return Xc - (radius_m**2 / zs)[:, None] * (ez - n * n[:, 2:3])


def project_at(R, C, leds_m, focal_px, cx, cy, radius_m=None):
    """Pinhole projection (N, 2) px and depth (N,) m of LED j with its own pose (R[j], C[j]); with
    ``radius_m`` (N,) the centre of the disc's image outline (:func:`outline_centre_points`; discs
    facing down), else the image of the LED centre."""
    Xc = jnp.einsum("nij,nj->ni", R, leds_m - C)
    z = Xc[:, 2]
    Q = Xc if radius_m is None else outline_centre_points(Xc, R, radius_m)
    qz = jnp.where(jnp.abs(Q[:, 2]) < 1e-9, 1e-9, Q[:, 2])
    uv = focal_px * Q[:, :2] / qz[:, None] + jnp.stack([cx, cy])
    return uv, z

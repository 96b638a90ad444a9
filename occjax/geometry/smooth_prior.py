"""Constant-velocity prior between a recording's frames (``occjax locate --smooth``).

The smoothed state of frame i is ``x_i = (delta_i, C_i, w_i, v_i)`` (12,): the pose at the
frame's start (as in :mod:`occjax.geometry.recording`: ``R_i = exp([delta_i]) R0_i``
world->camera, camera centre ``C_i`` m), the angular velocity ``w_i`` (camera axes, rad/s,
``R' = -[w] R``) and the velocity ``v_i`` (world, m/s). Within frame i an LED read at ``tau``
after the start is imaged from

    R(tau) = exp(-[w_i tau]) R_i,     C(tau) = C_i + tau v_i          (:func:`pose_at_time`)

so the rolling-shutter motion is the trajectory's own velocity, not a difference to a neighbour.
Between consecutive frames (``dt = t_{i+1} - t_i``) position and attitude follow a white-noise
acceleration model (the continuous constant-velocity model; Bar-Shalom, Li & Kirubarajan 2001,
sec. 6.2): per axis ``[p, v]`` with

    e = [p_{i+1} - p_i - dt v_i,  v_{i+1} - v_i],     cov(e) = q [[dt^3 / 3, dt^2 / 2], [dt^2 / 2, dt]]

and for the attitude ``p`` the rotation: ``e_R = log(R_{i+1} R_i^T) + dt w_i`` (zero when the
camera turns at the constant ``w_i``), ``e_w = R_i R_{i+1}^T w_{i+1} - w_i`` (both in camera-i
axes). With ``L`` the closed-form Cholesky factor of that covariance (q = 1), ``L^-1 e`` has two
rows per axis: ``r1 = e_p / sqrt(dt^3 / 3)`` (the displacement not explained by the velocity) and
``r2`` (the velocity change given that displacement). Each row kind and axis has its own level:
``r1 / sqrt(q1)``, ``r2 / sqrt(q2)``; at ``q1 = q2 = q`` this is the white-noise-acceleration
model exactly (:func:`cv_residuals`; tested against the matrix exponential's discretisation), and
``q1 -> 0`` is the piecewise-constant velocity of rolling-shutter interpolation (Hedborg et al.
2012; the simulator's motion) with a random walk of the velocity between frames. The twelve
levels (:data:`GROUPS`: position q1, q2 m^2/s^3 per world axis x, y, z; rotation q1, q2
rad^2/s^3 per camera axis) are variance components of the recording, estimated with the poses as
the IMU's and the pixels' noise levels are (:func:`update_q`). Per axis, because a walk is not
isotropic: it moves horizontally and bobs a little vertically, tilts and turns differently; one
level pooled over the axes made the frames the prior bridges (2 LEDs, 3 on a line) 2-3x
over-confident (docs/recording-model.md).

A frame's residuals then depend on its own state and the next frame's, so the normal equations
stay block-tridiagonal (12 x 12 blocks) and a frame whose own LEDs do not fix its pose (three
collinear LEDs, two LEDs) is determined through its neighbours, with the covariance that says
how well. Measured effect: docs/recording-model.md ("Smoothed trajectory").
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from occjax.geometry.rotation import so3_exp, so3_log

SP = 12
"""Parameters of a smoothed frame: rotation increment, centre, angular velocity, velocity."""
KINDS = ("process_position_q1", "process_position_q2", "process_rotation_q1", "process_rotation_q2")
TYPICAL_Q = np.full(12, 0.3)
"""Prior level of q (:data:`GROUPS`; m^2/s^3, rad^2/s^3): a hand-held camera of a
walking person changes its velocity by ~0.5 m/s and its angular velocity by ~0.5 rad/s within
~0.5 s."""
GROUPS = tuple(f"{k}_{a}" for k in KINDS for a in "xyz")
PRIOR_DOF = 2.0
"""Weight of that prior level, in pseudo-observations (as the IMU's: the data outweigh it)."""
ROWS = 12
"""Prior rows per frame: position [r1 (x, y, z), r2 (x, y, z)], rotation [r1 (3), r2 (3)] (one
group of :data:`GROUPS` each)."""


def pose_at_time(x, R0, tau):
    """Poses (R (N, 3, 3), C (N, 3)) at times tau (N,) s after the frame start of the smoothed state
    x (12,) on its reference rotation R0 (3, 3)."""
    R_i = so3_exp(x[:3]) @ R0
    R = so3_exp(-tau[:, None] * x[6:9]) @ R_i
    C = x[3:6] + tau[:, None] * x[9:12]
    return R, C


def whiten(e_p, e_v, dt):
    """``L^-1 [e_p; e_v]`` per axis for ``L L^T = [[dt^3/3, dt^2/2], [dt^2/2, dt]]`` (q = 1):
    ``L = [[sqrt(dt^3/3), 0], [sqrt(3 dt)/2, sqrt(dt)/2]]``. e_p, e_v (3,), dt > 0. Returns (6,)."""
    a = jnp.sqrt(dt**3 / 3.0)
    r1 = e_p / a
    r2 = 2.0 * (e_v - 1.5 * e_p / dt) / jnp.sqrt(dt)
    return jnp.concatenate([r1, r2])


def cv_residuals(x_i, x_n, R0_i, R0_n, dt, cv_w):
    """Whitened constant-velocity residuals (12,) from frame i to the next frame n: position r1 (3),
    r2 (3), rotation r1 (3), r2 (3), each times its cv_w (12,) = 1 / sqrt(q) (:data:`GROUPS`; a
    (4,) cv_w: one level per row kind, for every axis); zero where dt <= 0 (no link)."""
    on = dt > 0
    d = jnp.where(on, dt, 1.0)
    R_i = so3_exp(x_i[:3]) @ R0_i
    R_n = so3_exp(x_n[:3]) @ R0_n
    e_p = x_n[3:6] - x_i[3:6] - d * x_i[9:12]
    e_v = x_n[9:12] - x_i[9:12]
    e_r = so3_log(R_n @ R_i.T) + d * x_i[6:9]
    e_w = R_i @ R_n.T @ x_n[6:9] - x_i[6:9]
    r = jnp.concatenate([whiten(e_p, e_v, d), whiten(e_r, e_w, d)]) * jnp.repeat(cv_w, ROWS // cv_w.shape[0])
    return jnp.where(on, r, 0.0)


def links(t_s, usable, max_gap_s):
    """cv_dt (F,): t_{i+1} - t_i where frames i and i + 1 are both usable and at most max_gap_s
    apart, else 0 (no link). t_s (F,) sorted start times s, usable (F,) bool."""
    t = np.asarray(t_s, float)
    ok = np.asarray(usable, bool)
    dt = np.zeros(t.size)
    if t.size > 1:
        d = np.diff(t)
        link = ok[:-1] & ok[1:] & (d > 0) & (d <= max_gap_s)
        dt[:-1] = np.where(link, d, 0.0)
    return dt


def start_state(C0, n_frames):
    """(F, 12) smoothed start state: rotation increments 0, centres C0 (F0, 3), velocities 0
    (padding frames F0..F: 0)."""
    X = np.zeros((n_frames, SP))
    X[: len(C0), 3:6] = C0
    return X


def update_q(q, r, h, linked, n_led_rows):
    """One Foerstner update of q (12,) (:data:`GROUPS`) from the whitened residuals r (F, M) and hat-matrix diagonal
    h (F, M) at q; the prior rows are the last :data:`ROWS` columns (after ``n_led_rows`` + 3),
    linked (F,) bool the frames with a link. ``q <- (q |r_g|^2 + nu0 q0) / (rho_g + nu0)``,
    ``rho_g = sum (1 - h)`` over the group's rows. Returns (q_new (12,), {group: n, redundancy, ssq})."""
    r2 = np.asarray(r) ** 2
    red = 1.0 - np.asarray(h)
    start = n_led_rows + 3
    out, groups = np.array(q, float), {}
    k = ROWS // len(GROUPS)
    for g, name in enumerate(GROUPS):
        cols = slice(start + k * g, start + k * g + k)
        ssq = float(r2[linked, cols].sum()) * q[g]
        rho = float(red[linked, cols].sum())
        n = int(k * linked.sum())
        groups[name] = {"n": n, "redundancy": rho, "ssq": ssq}
        if n:
            out[g] = (ssq + PRIOR_DOF * TYPICAL_Q[g]) / (max(rho, 0.0) + PRIOR_DOF)
    return out, groups

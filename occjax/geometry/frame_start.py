"""LED centres moved to their frame's start: the per-frame model's one instant, for a rolling
shutter and for disc outlines.

A per-frame solver predicts the image of each LED *centre* at *one* pose. What the decoder
measures is the centre of the LED disc's *outline* (through the lens: not the image of the disc
centre, :func:`occjax.geometry.rolling_shutter.project_at`), imaged at the LED's *own* read-out
time ``tau`` (:func:`occjax.geometry.rolling_shutter.led_times`; up to a whole read-out, tens of
ms, after the frame start). This module moves every measured centre by the model's difference
between the two,

    u_start = u - (project_at(pose(tau), outline) - project_at(pose(0), centre)),

with ``pose(tau)`` interpolated between the frame's own fix and its neighbouring frame's fix
(:func:`~occjax.geometry.rolling_shutter.neighbours`, :func:`~occjax.geometry.rolling_shutter.pose_at`;
a gyroscope's angular velocity replaces the rotation's interpolation where the recording has
one), exactly the recording model's ``uv_at_start`` but from per-frame fixes. The shift's own
uncertainty, from the two fixes' pose covariances, is returned as a 2x2 covariance per LED
(``J_i Sigma_i J_i^T + J_n Sigma_n J_n^T``) to be added to the centre covariance: the motion the
fixes do not pin down stays in the noise the model check tests against, and so does the
velocity's change across the frame, measured by the shift from the previous frame's motion minus
the shift from the next one's (outer product per LED; the whole shift where only one side has a
fix). A frame without a usable neighbour gets the outline shift only (``moved`` False). Measured effect: docs/model-check.md.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from occjax.compiled import exported_jit
from occjax.geometry.camera import NoDistortion
from occjax.geometry.padding import pad_axis0
from occjax.geometry.rolling_shutter import led_times, neighbours, pose_at, project_at
from occjax.geometry.rotation import so3_exp, so3_exp_np, so3_log

CHUNK = 64  # frames per compiled call
GAP_FRAMES = 2.5
"""A neighbour more than this many median frame intervals away is no neighbour (a gap in the
recording: the motion between them is not constant-velocity)."""


def default_gap_s(t_s) -> float:
    """The farthest neighbour (s): :data:`GAP_FRAMES` median frame intervals of the sorted frame
    times ``t_s`` (F,) s; 0 for a single frame."""
    t = np.asarray(t_s, float)
    return GAP_FRAMES * float(np.median(np.diff(t))) if t.size > 1 else 0.0


def _shift(x_i, x_p, x_n, R_i, R_p, R_n, leds, radius, s_pos, s_rot, tau, omega, f, cx, cy, lens):
    """(N, 2) px: outline centre at each LED's time minus the LED centre's image at the frame start.

    Poses ``exp(x[:3]) R``, ``x[3:]`` of the frame (x_i (6,)) and of the frames before and after it
    that give its motion (x_p, x_n; p = i or n = i one-sided, p = n = i: none): the motion over
    ``D = t_n - t_p`` is that of p -> n (a central difference), applied from the frame's own pose
    through a virtual neighbour ``C_v = C_i + C_n - C_p``, ``R_v = exp(-log(R_p R_n^T)) R_i`` and
    :func:`~occjax.geometry.rolling_shutter.pose_at` with ``s = tau / D``."""
    Ri, Ci = so3_exp(x_i[:3]) @ R_i, x_i[3:]
    Rp, Cp = so3_exp(x_p[:3]) @ R_p, x_p[3:]
    Rn, Cn = so3_exp(x_n[:3]) @ R_n, x_n[3:]
    Rv = so3_exp(-so3_log(Rp @ Rn.T)) @ Ri
    Cv = Ci + Cn - Cp
    Rj, Cj = pose_at(Ri, Ci, Rv, Cv, s_pos, s_rot, tau, omega)
    uv_t, _ = project_at(Rj, Cj, leds, f, cx, cy, radius, lens)
    N = leds.shape[0]
    uv_0, _ = project_at(
        jnp.broadcast_to(Ri, (N, 3, 3)), jnp.broadcast_to(Ci, (N, 3)), leds, f, cx, cy, distortion=lens
    )
    return uv_t - uv_0


@exported_jit(name="geometry.frame_start.shifts")
def _shifts(C, R, cov, leds, radius, s_pos, s_rot, tau, omega, f, cx, cy, lens):
    """Batched over frames: shift (B, N, 2) px and its covariance (B, N, 2, 2) px^2. C (B, 3, 3),
    R (B, 3, 3, 3), cov (B, 3, 6, 6): the frame, its p and its n (the pose covariance 0 for p or n
    where it is the frame itself: its own fix's error is re-estimated with the moved centres)."""

    def one(Ck, Rk, Sk, L, r, sp, sr, t, w, fk, cxk, cyk):
        xs = [jnp.concatenate([jnp.zeros(3), Ck[j]]) for j in range(3)]
        args = (Rk[0], Rk[1], Rk[2], L, r, sp, sr, t, w, fk, cxk, cyk, lens)
        d = _shift(*xs, *args)
        Js = jax.jacfwd(_shift, argnums=(1, 2))(*xs, *args)  # (N, 2, 6) each
        cov = sum(jnp.einsum("nak,kl,nbl->nab", J, Sk[j + 1], J) for j, J in enumerate(Js))
        return d, cov

    return jax.vmap(one)(C, R, cov, leds, radius, s_pos, s_rot, tau, omega, f, cx, cy)


def motion_partners(t_s, usable, max_gap_s):
    """The frames whose fixes give each frame's motion, as (p, n) index pairs with ``p <= i <= n``
    (the motion over ``t_n - t_p`` is that of p -> n): primary, the rolling-shutter model's
    (:func:`~occjax.geometry.rolling_shutter.neighbours`: the next usable frame, else the previous
    one; ``p = n = i``: none); second, the previous frame where the primary is the next one,
    else none. Returns (p1, n1, p2, n2), each (F,) int."""
    F = len(t_s)
    i = np.arange(F)
    nb, dt = neighbours(t_s, usable, max_gap_s)
    fwd, bwd = np.isfinite(dt) & (dt > 0), np.isfinite(dt) & (dt < 0)
    p1, n1 = np.where(bwd, nb, i), np.where(fwd, nb, i)
    t = np.asarray(t_s, float)
    ok = np.asarray(usable, bool)
    prev_ok = np.zeros(F, bool)
    if F > 1:
        prev_ok[1:] = ok[:-1] & (np.diff(t) > 0) & (np.diff(t) <= max_gap_s)
    two = fwd & prev_ok
    return p1, n1, np.where(two, i - 1, i), i


def frame_start_points(
    uv_px,
    leds_m,
    mask,
    radius_m,
    rvec,
    position_m,
    cov_pose,
    usable,
    t_s,
    focal_px,
    cx,
    cy,
    distortion=None,
    readout_axis="rows",
    row_time_s=None,
    exposure_s=None,
    gyro=None,
    max_gap_s=None,
    return_pose_cov=False,
):
    """Measured LED centres moved to the images of the LED centres at each frame's start.

    uv_px (F, N, 2) px measured (outline) centres, leds_m (F, N, 3) m, mask (F, N), radius_m (F, N)
    m disc radii (0: a point); the frames' fixes: rvec (F, 3) world->camera, position_m (F, 3) m,
    cov_pose (F, 6, 6) over [rotation increment rad (``R = exp([d]) R_hat``), position m] (NaN:
    none), usable (F,) bool (a fix that may serve as a neighbour); t_s (F,) frame start times s
    (sorted); focal_px, cx, cy scalars or (F,) px; distortion the lens
    (:class:`~occjax.geometry.camera.AbstractDistortion`, None: pinhole); the rolling shutter
    (row_time_s None: frames are instants); gyro (F, 3) rad/s camera axes (NaN rows: none) or None;
    max_gap_s: the farthest neighbour (default :data:`GAP_FRAMES` median intervals).

    Returns (uv_start (F, N, 2) px, cov_shift (F, N, 2, 2) px^2 to add to the centres'
    covariances, moved (F,) bool: the frame's motion came from a neighbour or a gyroscope; shift
    (F, N, 2) px, 0 where masked); with ``return_pose_cov`` also the part of cov_shift that is the
    fixes' pose covariances propagated (F, N, 2, 2) px^2 (without the velocity change's)."""
    uv = np.asarray(uv_px, float)
    F, N = uv.shape[:2]
    mask = np.asarray(mask, bool)
    t = np.asarray(t_s, float)
    ok = np.asarray(usable, bool) & np.all(np.isfinite(rvec), 1) & np.all(np.isfinite(position_m), 1)
    gap = default_gap_s(t) if max_gap_s is None else max_gap_s
    p1, n1, p2, n2 = motion_partners(t, ok, gap)
    D1, D2 = t[n1] - t[p1], t[n2] - t[p2]
    has_nb = D1 > 0
    tau = np.zeros((F, N)) if row_time_s is None else led_times(uv, readout_axis, row_time_s, exposure_s)
    tau = tau * ok[:, None]
    gyro_on = np.zeros(F, bool) if gyro is None else np.all(np.isfinite(gyro), 1)
    omega = np.where(gyro_on[:, None], np.nan_to_num(np.asarray(gyro, float)) if gyro is not None else 0.0, 0.0)
    omega = np.where(ok[:, None], omega, 0.0)
    frac = lambda D: np.where((D > 0)[:, None], tau / np.where(D > 0, D, 1.0)[:, None], 0.0)
    s1, s2 = frac(D1), frac(D2)
    moved = (has_nb | gyro_on) & ok & (row_time_s is not None)
    R = so3_exp_np(np.nan_to_num(np.asarray(rvec, float)))
    C = np.nan_to_num(np.asarray(position_m, float))
    cov = np.nan_to_num(np.asarray(cov_pose, float)[:, :6, :6])
    cov = np.where(ok[:, None, None], cov, 0.0)
    i = np.arange(F)
    # masked slots and frames without a fix: a point 1 m in front of the camera (finite filler)
    ahead = C + np.einsum("fji,j->fi", R, np.array([0.0, 0.0, 1.0]))
    L = np.where(mask[..., None], np.asarray(leds_m, float), ahead[:, None, :])
    r = np.where(mask, np.nan_to_num(np.asarray(radius_m, float)), 0.0)
    per = lambda x: np.broadcast_to(np.asarray(x, float), (F,)).copy()
    f, cxf, cyf = per(focal_px), per(cx), per(cy)
    f = np.where(np.isfinite(f) & (f > 0), f, 1.0)
    lens = NoDistortion() if distortion is None else distortion

    def shifts(p, n, s):
        trio = np.stack([i, p, n], 1)  # (F, 3)
        cov3 = np.where((trio != i[:, None])[..., None, None], cov[trio], 0.0)
        s_rot = np.where(gyro_on[:, None], 0.0, s)
        out, out_cov = np.zeros((F, N, 2)), np.zeros((F, N, 2, 2))
        for a in range(0, F, CHUNK):
            rows = np.arange(a, min(F, a + CHUNK))
            pad = lambda x, v=0.0: pad_axis0(x, CHUNK, v)
            R3 = np.concatenate([R[trio[rows]], np.broadcast_to(np.eye(3), (CHUNK - rows.size, 3, 3, 3))])
            d, c = _shifts(
                pad(C[trio[rows]]), R3, pad(cov3[rows]), pad(L[rows], 1.0), pad(r[rows]), pad(s[rows]),
                pad(s_rot[rows]), pad(tau[rows]), pad(omega[rows]), pad(f[rows], 1.0), pad(cxf[rows]),
                pad(cyf[rows]), lens,
            )  # fmt: skip
            out[rows], out_cov[rows] = np.asarray(d)[: rows.size], np.asarray(c)[: rows.size]
        return out, out_cov

    shift, cov_shift = shifts(p1, n1, s1)
    # how well the motion is known: the change of the velocity across the frame (the shift from the
    # other side's motion minus this one's); with one side only, the whole motion shift
    alt, _ = shifts(p2, n2, s2)  # p2 = n2 = i: the outline shift alone
    dd = np.where(mask[..., None], shift - alt, 0.0)
    cov_from_poses = cov_shift
    cov_shift = cov_shift + dd[..., :, None] * dd[..., None, :]
    good = mask & ok[:, None] & np.all(np.isfinite(shift), -1) & np.all(np.isfinite(cov_shift), (-2, -1))
    shift = np.where(good[..., None], shift, 0.0)
    cov_shift = np.where(good[..., None, None], cov_shift, 0.0)
    if return_pose_cov:
        return uv - shift, cov_shift, moved, shift, np.where(good[..., None, None], cov_from_poses, 0.0)
    return uv - shift, cov_shift, moved, shift

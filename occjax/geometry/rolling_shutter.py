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

import jax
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


def outline_centre_point(Xc, n, r):
    """Camera-frame point(s) (..., 3) whose projection is the centre of a disc's image outline: disc
    centre X_c (..., 3) camera frame m, unit normal n (..., 3) camera frame, radius r (...,) m.

    A disc images as an ellipse whose centre is not the image of the disc centre (the perspective
    offset): with the plane's homography H = [e1 e2 X_c] and the circle's conic diag(1, 1, -r^2),
    the ellipse centre (pole of the line at infinity, C^-1 e_3 = H diag(1, 1, -1/r^2) H^T e_3) is
    the image of

        Q = X_c - (r^2 / Z_c) (e_z - n n_z).

    0 radius: Q = X_c. Tested against the closed-form rim conic and the simulator's rim ellipses."""
    z = Xc[..., 2:3]
    zs = jnp.where(jnp.abs(z) < 1e-9, 1e-9, z)
    ez = jnp.zeros_like(Xc).at[..., 2].set(1.0)
    return Xc - (jnp.asarray(r)[..., None] ** 2 / zs) * (ez - n * n[..., 2:3])


def outline_centre_points(Xc, R, radius_m, normal_w=(0.0, 0.0, -1.0)):
    """:func:`outline_centre_point` (N, 3) of discs facing ``normal_w`` (world frame) seen with
    rotation(s) R (3, 3) or (N, 3, 3) world -> camera: X_c (N, 3) camera frame m, radius (N,) m."""
    n = (
        R @ jnp.asarray(normal_w, jnp.float64)
        if R.ndim == 2
        else jnp.einsum("nij,j->ni", R, jnp.asarray(normal_w, jnp.float64))
    )
    return outline_centre_point(Xc, jnp.broadcast_to(n, Xc.shape), radius_m)


def _disc_image_conic(Xc, n, r):
    """Centre x0 (2,) and shape S (2, 2) of a disc's image ellipse in normalised coordinates,
    ``{x0 + E (cos t, sin t)}``, ``E E^T = S``: disc centre Xc (3,) camera frame m, unit normal n
    (3,), radius r m. The plane's homography ``H = [r e1, r e2, Xc]`` (e1, e2 orthonormal, normal
    to n) maps the unit circle ``diag(1, 1, -1)`` to the conic ``H^-T diag(1, 1, -1) H^-1``."""
    a = jnp.where(jnp.abs(n[0]) < 0.9, jnp.array([1.0, 0.0, 0.0]), jnp.array([0.0, 1.0, 0.0]))
    e1 = jnp.cross(n, a)
    e1 = e1 / jnp.linalg.norm(e1)
    e2 = jnp.cross(n, e1)
    H = jnp.stack([r * e1, r * e2, Xc], -1)
    Hi = jnp.linalg.inv(H)
    Ci = Hi.T @ jnp.diag(jnp.array([1.0, 1.0, -1.0])) @ Hi
    M, m, c = Ci[:2, :2], Ci[:2, 2], Ci[2, 2]
    x0 = -jnp.linalg.solve(M, m)
    k = m @ jnp.linalg.solve(M, m) - c
    return x0, k * jnp.linalg.inv(M)


def distorted_outline_centre(Xc, n, r, distortion):
    """Normalised distorted coordinates (2,) of the centre of a disc's image outline through a lens
    (one LED: Xc (3,), unit normal n (3,) camera frame, radius r m).

    The lens maps the undistorted outline ellipse ``x0 + E (cos t, sin t)`` to a curve that is not
    an ellipse: ``D(x0) + J E u(t) + 1/2 D''[E u, E u] + O(r^3)``. An ellipse fitted to it (the
    decoder's outline, the simulator's rim conic) takes the first harmonic of the displacement
    normal to the affine ellipse; with ``A = (J E)^-1`` and the second-order term
    ``A delta = c0 + c1 cos 2t + s1 sin 2t`` (``c0 = A (Daa + Dbb) / 4``, ``c1 = A (Daa - Dbb) /
    4``, ``s1 = A Dab / 2``; ``a, b`` the columns of E) its centre moves by ``J E (c0x + c1x / 2 +
    s1y / 2, c0y - c1y / 2 + s1x / 2)`` from ``D(x0)``. Tested against the simulator's rim conics."""
    x0, S = _disc_image_conic(Xc, n, r)
    E = jnp.linalg.cholesky(S)
    J = jax.jacfwd(distortion.distort)(x0)
    D2 = jax.hessian(distortion.distort)(x0)  # (2, 2, 2): d^2 D_i / dx_j dx_k
    a, b = E[:, 0], E[:, 1]
    q = lambda u, v: jnp.einsum("ijk,j,k->i", D2, u, v)
    JE = J @ E
    A = jnp.linalg.inv(JE)
    c0 = A @ (q(a, a) + q(b, b)) / 4
    c1 = A @ (q(a, a) - q(b, b)) / 4
    s1 = A @ q(a, b) / 2
    shift = jnp.stack([c0[0] + c1[0] / 2 + s1[1] / 2, c0[1] - c1[1] / 2 + s1[0] / 2])
    return distortion.distort(x0) + JE @ shift


LINE_SAMPLES = 48
"""Points of the outline in :func:`sampled_outline_centre` (the effect is a few hundredths of a
pixel; 48 points reproduce an ellipse fitted to the outline's crossings of every line to ~1e-4 px
on 30-100 px discs through k1 -0.2 and the phone-photo lens, ``tests/test_recording_model_lens.py``)."""


def line_axis(readout_axis: str | None):
    """The image axis (2,) along which the read-out lines are stacked (the line coordinate): (0, 1)
    for "rows" (lines of constant v), (1, 0) for "cols"; (0, 0) for None (the outline sampled
    uniformly)."""
    if readout_axis is None:
        return np.zeros(2)
    if readout_axis not in ("rows", "cols"):
        raise ValueError(f"readout_axis must be 'rows' or 'cols', got {readout_axis!r}")
    return np.array([0.0, 1.0]) if readout_axis == "rows" else np.array([1.0, 0.0])


def sampled_outline_centre(Xc, n, r, distortion, axis, n_points: int = LINE_SAMPLES):
    """Normalised distorted coordinates (2,) of the centre of the ellipse that the decoder fits to a
    disc's outline through a lens, which it samples where the outline crosses the read-out lines
    (one LED: Xc (3,), unit normal n (3,) camera frame, radius r m; ``axis`` (2,) from
    :func:`line_axis`, (0, 0): the outline sampled uniformly, as :func:`distorted_outline_centre`).

    Through a lens the outline ``D(x0 + E u(t))`` is no ellipse, and a fitted ellipse's centre
    depends on where the outline is sampled: the lens' second-order term moves the outline by a
    third harmonic of t normal to it, which a uniform sampling leaves out of the centre but the
    lines' crossings, ``|dl/dt|`` points per unit t (``l`` the line coordinate), weight into it
    (0.0005-0.02 px on the phone-photo lens, 70 px discs). Here the outline is sampled at
    ``n_points`` equal steps of t, each point weighted by ``|dl/dt|``, and the conic
    ``q^T q + a (qx^2 - qy^2) + b qx qy + c . q + e = 0`` is fitted to the points in the
    coordinates ``q = (J E)^-1 (p - D(x0))`` of the affine image of the undistorted ellipse, where
    it is near the unit circle (an algebraic fit is affine invariant to first order:
    ``cv2.fitEllipseDirect`` in pixels, as the decoder, gives the same centre; the decoder's
    circle fit too, its design being the ellipse's less the even harmonics, which a
    ``t -> t + pi`` symmetric weight does not couple to the centre). Tested against
    ``cv2.fitEllipseDirect`` on the exact outline's crossings of the lines."""
    x0, S = _disc_image_conic(Xc, n, r)
    E = jnp.linalg.cholesky(S)
    t = (jnp.arange(n_points) + 0.5) * (2 * jnp.pi / n_points)
    U = jnp.stack([jnp.cos(t), jnp.sin(t)], -1)
    dU = jnp.stack([-jnp.sin(t), jnp.cos(t)], -1)
    p, dp = jax.jvp(distortion.distort, (x0 + U @ E.T,), (dU @ E.T,))
    ax = jnp.asarray(axis, jnp.float64)
    w = jnp.where(jnp.any(ax != 0), jnp.abs(dp @ ax), 1.0)
    D0 = distortion.distort(x0)
    JE = jax.jacfwd(distortion.distort)(x0) @ E
    q = (p - D0) @ jnp.linalg.inv(JE).T
    qx, qy = q[:, 0], q[:, 1]
    M = jnp.stack([qx * qx - qy * qy, qx * qy, qx, qy, jnp.ones_like(qx)], -1)
    Mw = M * w[:, None]
    th = jnp.linalg.solve(Mw.T @ M, -(Mw.T @ (qx * qx + qy * qy)))
    Q = jnp.array([[2 * (1 + th[0]), th[1]], [th[1], 2 * (1 - th[0])]])
    qc = jnp.linalg.solve(Q, -th[2:4])
    return D0 + JE @ qc


def outline_centre_px(Xc, n, r, camera, axis=None):
    """Pixel centre (2,) of one disc's image outline through ``camera`` (a
    :class:`~occjax.geometry.camera.Camera`): disc centre Xc (3,) camera frame m, unit normal n (3,)
    camera frame, radius r m (0: the image of the point Xc). Pinhole: the image of
    :func:`outline_centre_point`; through a lens: :func:`distorted_outline_centre` (the lens applied to
    the pinhole outline centre alone misses its second-order term, up to 0.5 px on 140 px discs far
    off-axis); with ``axis`` (2,) (:func:`line_axis`) the centre of the ellipse fitted to the
    outline's crossings of the read-out lines, which the decoder measures
    (:func:`sampled_outline_centre`; a pinhole's outline is an ellipse, whose centre does not depend
    on the sampling). Differentiable in every argument, the lens coefficients included."""
    from occjax.geometry.camera import NoDistortion, project_camera_points

    if isinstance(camera.distortion, NoDistortion):
        return project_camera_points(outline_centre_point(Xc, n, r), camera)
    z = jnp.where(jnp.abs(Xc[2]) < 1e-9, 1e-9, Xc[2])
    Xs = Xc.at[2].set(z)
    rr = jnp.where(r > 0, r, 1e-6 * jnp.abs(z))  # a point: the limit r -> 0
    if axis is None:
        return camera.intrinsics.to_pixels(distorted_outline_centre(Xs, n, rr, camera.distortion))
    return camera.intrinsics.to_pixels(sampled_outline_centre(Xs, n, rr, camera.distortion, axis))


def project_at(
    R, C, leds_m, focal_px, cx, cy, radius_m=None, distortion=None, normal_w=(0.0, 0.0, -1.0), axis=None
):
    """Projection (N, 2) px and depth (N,) m of LED j with its own pose (R[j], C[j]) through the
    camera model of :mod:`occjax.geometry.camera` (pinhole focal_px, cx, cy and the lens
    ``distortion``, an :class:`~occjax.geometry.camera.AbstractDistortion`; None: none; OpenCV's
    model: equals ``cv2.projectPoints``); with ``radius_m`` (N,) the centre of the disc's image
    outline (discs facing ``normal_w``: :func:`outline_centre_points`, through a lens
    :func:`distorted_outline_centre`; with ``axis`` (2,) (:func:`line_axis`) the outline sampled on the read-out
    lines, :func:`sampled_outline_centre`), else the image of the LED centre."""
    from occjax.geometry.camera import NoDistortion, pinhole, project_camera_points

    Xc = jnp.einsum("nij,nj->ni", R, leds_m - C)
    z = Xc[:, 2]
    lens = NoDistortion() if distortion is None else distortion
    cam = pinhole(focal_px, cx, cy, distortion=lens)
    if radius_m is None:
        return project_camera_points(Xc, cam), z
    n = jnp.einsum("nij,j->ni", R, jnp.asarray(normal_w, jnp.float64))
    return jax.vmap(outline_centre_px, in_axes=(0, 0, 0, None, None))(Xc, n, radius_m, cam, axis), z

"""Centre of a disc's image outline through a distorted lens (numpy, float64, px).

Through a pinhole the rim of a disc images as an ellipse, centre c0 (the image of
:func:`occjax.geometry.rolling_shutter.outline_centre_points`) and shape S = R diag(a^2, b^2) R^T
(the points c0 + M u, |u| = 1, M M^T = S). Through a lens with pixel distortion map D the rim is
D(c0 + M u) = D(c0) + J M u + 1/2 H[M u, M u] + ...: the quadratic part is no conic (it adds a
third harmonic, an egg shape), and its first harmonic along the outline normal is a translation,
which is what a conic (or circle) fitted to the outline picks up:

    centre = D(c0) + (2 sum_ij H_ijm S_ij + sum_jk H_mjk S_jk) / 8,   H_ijk = d^2 D_i / dx_j dx_k

(for a circle, S = a^2 I: the normal displacement is 1/2 a^2 sum H_ijk u_i u_j u_k, whose cos t
harmonic uses mean(u_i u_j u_k u_m) = (d_ij d_km + d_ik d_jm + d_im d_jk) / 8; the plain mean of
the displacement, H : S / 4, is 1.5x too small). On the phone-photo-2fsook scenario (140 px discs
1550 px off-axis) the term is up to 0.5 px and this formula matches the simulator's rim-conic
centre to <= 0.007 px (``tests/test_centre_radial_bias.py``). The decoder reports that centre;
a solver that distorts the projected disc centre misses the term (docs/decoder.md, "Distorted
outlines").
"""

from __future__ import annotations

import numpy as np


def distort_px(uv, fx, fy, cx, cy, k1=0.0, k2=0.0, p1=0.0, p2=0.0, k3=0.0):
    """Pinhole pixels (..., 2) -> distorted pixels (OpenCV radial-tangential model)."""
    uv = np.asarray(uv, np.float64)
    x, y = (uv[..., 0] - cx) / fx, (uv[..., 1] - cy) / fy
    r2 = x * x + y * y
    rad = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * rad + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * rad + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return np.stack([xd * fx + cx, yd * fy + cy], -1)


def distorted_outline_centre(c0, S, fx, fy, cx, cy, distortion=(0.0,) * 5, h_px: float = 2.0):
    """Centre (N, 2) px of the distorted image outline of discs whose pinhole outline is the ellipse
    with centre c0 (N, 2) px and shape S (N, 2, 2) px^2 (semi-axes a, b: S = R diag(a^2, b^2) R^T);
    distortion: OpenCV (k1, k2, p1, p2, k3). H by central differences of step ``h_px``."""
    c0 = np.atleast_2d(np.asarray(c0, np.float64))
    S = np.asarray(S, np.float64).reshape(-1, 2, 2)
    D = lambda p: distort_px(p, fx, fy, cx, cy, *distortion)  # noqa: E731
    e = np.eye(2) * h_px
    H = np.zeros((len(c0), 2, 2, 2))  # H[n, i, j, k]
    for j in range(2):
        for k in range(2):
            a, b = e[j], e[k]
            H[:, :, j, k] = (D(c0 + a + b) - D(c0 + a - b) - D(c0 - a + b) + D(c0 - a - b)) / (4 * h_px * h_px)
    corr = (2 * np.einsum("nijm,nij->nm", H, S) + np.einsum("nmjk,njk->nm", H, S)) / 8
    return D(c0) + corr


def ellipse_shape(a, b, angle_rad):
    """S = R diag(a^2, b^2) R^T (..., 2, 2) px^2 of ellipses with semi-axes a, b and major-axis angle."""
    a, b, t = (np.asarray(v, np.float64) for v in (a, b, angle_rad))
    c, s = np.cos(t), np.sin(t)
    R = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)
    return R @ (np.stack([a * a, b * b], -1)[..., None] * np.swapaxes(R, -1, -2))

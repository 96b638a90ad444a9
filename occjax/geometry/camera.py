"""Camera model: intrinsics and projection (conventions of :mod:`occjax.geometry.rotation`).

K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]; radial distortion (optional) is OpenCV's k1, k2 on
normalised coordinates.
"""

from __future__ import annotations

import jax.numpy as jnp

from occjax.geometry.rotation import so3_exp


def intrinsics(fx, fy=None, cx=0.0, cy=0.0):
    """K (3, 3) in pixels."""
    fy = fx if fy is None else fy
    z = jnp.zeros_like(jnp.asarray(fx, dtype=jnp.float64))
    return jnp.array([[fx, z, cx], [z, fy, cy], [z, z, z + 1.0]], dtype=jnp.float64)


def world_to_camera(points_w, rvec, tvec):
    """(N, 3) world points -> (N, 3) camera-frame points (m)."""
    return jnp.asarray(points_w) @ so3_exp(rvec).T + tvec


def project(points_w, rvec, tvec, fx, fy=None, cx=0.0, cy=0.0, k1=0.0, k2=0.0):
    """Pinhole projection with optional radial distortion. (N, 3) world m -> (N, 2) pixels.

    Matches ``cv2.projectPoints(points, rvec, tvec, K, (k1, k2, 0, 0))``.
    """
    fy = fx if fy is None else fy
    Xc = world_to_camera(points_w, rvec, tvec)
    xn = Xc[..., :2] / Xc[..., 2:3]
    r2 = jnp.sum(xn * xn, -1, keepdims=True)
    xd = xn * (1.0 + k1 * r2 + k2 * r2 * r2)
    return jnp.stack([fx * xd[..., 0] + cx, fy * xd[..., 1] + cy], -1)

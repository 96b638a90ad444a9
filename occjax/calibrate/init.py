"""Initial focal length and poses for the bundle, batched over frames (JAX).

For a planar LED map (ceiling lights), each frame's plane-to-image homography ``H ~ K [r1 r2 t]``
gives two constraints on ``omega = K^-T K^-1`` (Zhang 2000). With the principal point known
(pixels shifted by ``c``), ``omega = diag(x, x, 1)``, ``x = 1 / f^2``, and the constraints are
linear in ``x``::

    (a1 a2 + b1 b2) x + c1 c2 = 0          (h1^T omega h2 = 0)
    (a1^2 + b1^2 - a2^2 - b2^2) x + c1^2 - c2^2 = 0   (|h1|_omega = |h2|_omega)

where ``h1 = (a1, b1, c1), h2 = (a2, b2, c2)`` are the first two columns of the (normalised) H.
They vanish for a fronto-parallel frame (c1 = c2 = 0): f is then undetermined, exactly the
degeneracy that :mod:`occjax.calibrate.identifiability` reports. Poses follow from
``K^-1 H = lambda [r1 r2 t]`` with the rotation projected onto SO(3).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from occjax.geometry import so3_log


def plane_frame(world, mask):
    """Per frame, an orthonormal basis of the plane of the observed points.

    world (F, L, 3), mask (F, L) -> origin (F, 3), E (F, 3, 3) with columns e1, e2, n (det +1),
    planarity (F,) = smallest singular value / largest (0 for exactly planar points).
    """
    m = mask[..., None].astype(world.dtype)
    n = jnp.maximum(jnp.sum(m, 1), 1.0)
    o = jnp.sum(world * m, 1) / n
    d = (world - o[:, None]) * m
    _, s, vt = jnp.linalg.svd(d, full_matrices=False)
    e1, e2 = vt[:, 0], vt[:, 1]
    nrm = jnp.cross(e1, e2)
    E = jnp.stack([e1, e2, nrm], -1)
    return o, E, s[:, 2] / jnp.maximum(s[:, 0], 1e-300)


def _homography_one(p, uv, m):
    """DLT homography with Hartley normalisation; p (L, 2) plane coords, uv (L, 2), m (L,)."""
    w = m.astype(p.dtype)
    n = jnp.maximum(jnp.sum(w), 1.0)

    def norm_T(x):
        mu = jnp.sum(x * w[:, None], 0) / n
        s = jnp.sqrt(2.0) / jnp.maximum(jnp.sum(jnp.linalg.norm(x - mu, axis=1) * w) / n, 1e-12)
        return jnp.array([[s, 0, -s * mu[0]], [0, s, -s * mu[1]], [0, 0, 1.0]])

    Tp, Tu = norm_T(p), norm_T(uv)
    ph = jnp.concatenate([p, jnp.ones_like(p[:, :1])], 1) @ Tp.T
    uh = jnp.concatenate([uv, jnp.ones_like(uv[:, :1])], 1) @ Tu.T
    z = jnp.zeros_like(ph)
    r1 = jnp.concatenate([-ph, z, uh[:, :1] * ph], 1)
    r2 = jnp.concatenate([z, -ph, uh[:, 1:2] * ph], 1)
    A = jnp.concatenate([r1 * w[:, None], r2 * w[:, None]], 0)
    _, sv, vt = jnp.linalg.svd(A, full_matrices=True)
    Hn = vt[-1].reshape(3, 3)
    H = jnp.linalg.inv(Tu) @ Hn @ Tp
    # a unique solution needs the 8th singular value clearly above zero (fails e.g. for 4 points
    # with 3 collinear)
    cond = sv[7] / jnp.maximum(sv[0], 1e-300)
    return H / jnp.linalg.norm(H), cond


@jax.jit
def homographies(world, uv, mask):
    """Plane-to-image homographies per frame.

    Returns H (F, 3, 3), o (F, 3), E (F, 3, 3), planarity (F,), ok (F,) bool (>= 4 points and a
    well-conditioned DLT)."""
    o, E, planarity = plane_frame(world, mask)
    p = jnp.einsum("fli,fij->flj", world - o[:, None], E)[..., :2]
    H, cond = jax.vmap(_homography_one)(p, uv, mask)
    ok = (jnp.sum(mask, 1) >= 4) & (cond > 1e-6)
    return H, o, E, planarity, ok


@jax.jit
def focal_from_homographies(H, cx, cy, valid):
    """f from Zhang's constraints with known principal point: per frame the least-squares
    ``x = 1/f^2`` of each constraint, then their median over the valid frames (robust to a few
    wrongly decoded or nearly fronto-parallel frames; the bundle refines it).

    H (F, 3, 3), valid (F,) bool. Returns (f, x) (NaN f when x <= 0).
    """
    T = jnp.array([[1.0, 0.0, -cx], [0.0, 1.0, -cy], [0.0, 0.0, 1.0]])
    Hc = T @ H
    Hc = Hc / jnp.linalg.norm(Hc, axis=(1, 2), keepdims=True)
    a1, b1, c1 = Hc[:, 0, 0], Hc[:, 1, 0], Hc[:, 2, 0]
    a2, b2, c2 = Hc[:, 0, 1], Hc[:, 1, 1], Hc[:, 2, 1]
    A = jnp.concatenate([a1 * a2 + b1 * b2, a1**2 + b1**2 - a2**2 - b2**2])
    b = -jnp.concatenate([c1 * c2, c1**2 - c2**2])
    xi = jnp.where(jnp.concatenate([valid, valid]), b / jnp.where(A == 0, 1e-300, A), jnp.nan)
    x = jnp.nanmedian(xi)
    return jnp.where(x > 0, 1.0 / jnp.sqrt(jnp.where(x > 0, x, 1.0)), jnp.nan), x


@jax.jit
def poses_from_homographies(H, o, E, f, cx, cy):
    """World-to-camera (rvec, tvec) per frame from plane homographies and K. (F, 3), (F, 3)."""
    Kinv = jnp.array([[1.0 / f, 0.0, -cx / f], [0.0, 1.0 / f, -cy / f], [0.0, 0.0, 1.0]])
    M = Kinv @ H  # (F, 3, 3) ~ [r1 r2 t]
    lam = 2.0 / (jnp.linalg.norm(M[:, :, 0], axis=1) + jnp.linalg.norm(M[:, :, 1], axis=1))
    M = M * lam[:, None, None]
    sgn = jnp.where(M[:, 2, 2] < 0, -1.0, 1.0)  # plane origin in front of the camera
    M = M * sgn[:, None, None]
    r1, r2, t = M[:, :, 0], M[:, :, 1], M[:, :, 2]
    R0 = jnp.stack([r1, r2, jnp.cross(r1, r2)], -1)
    u, _, vt = jnp.linalg.svd(R0)
    d = jnp.linalg.det(u @ vt)
    u = u.at[:, :, 2].multiply(d[:, None])
    R_pc = u @ vt  # plane-to-camera
    R = R_pc @ jnp.swapaxes(E, 1, 2)  # world-to-camera
    tvec = t - jnp.einsum("fij,fj->fi", R, o)
    return so3_log(R), tvec


def poses_pnp(world, uv, mask, f, cx, cy):
    """Fallback pose init for a non-planar map: ``cv2.solvePnP`` per frame (init only, not in the
    estimation loop). Returns (F, 3), (F, 3) and ok (F,) bool."""
    import cv2

    world, uv, mask = np.asarray(world), np.asarray(uv), np.asarray(mask)
    K = np.array([[f, 0, cx], [0, f, cy], [0, 0, 1.0]])
    F = uv.shape[0]
    rv, tv, ok = np.zeros((F, 3)), np.zeros((F, 3)), np.zeros(F, bool)
    for i in range(F):
        m = mask[i]
        if m.sum() < 4:
            continue
        good, r, t = cv2.solvePnP(world[i, m], uv[i, m], K, None, flags=cv2.SOLVEPNP_SQPNP)
        if good:
            rv[i], tv[i], ok[i] = r[:, 0], t[:, 0], True
    return rv, tv, ok

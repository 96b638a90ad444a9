"""The camera model: intrinsics and lens distortion as ``eqx.Module`` s, one ``project`` and one
``undistort`` (OpenCV's calib3d model; conventions of :mod:`occjax.geometry.rotation`).

A camera-frame point ``X_c = (X, Y, Z)`` has normalised coordinates ``x_n = (X / Z, Y / Z)``; the
distortion maps them to ``x_d`` (:class:`NoDistortion`, or :class:`RadialTangential` with
OpenCV's ``k1, k2, p1, p2, k3``); the intrinsics map ``x_d`` to pixels,
``u = fx x_d + skew y_d + cx``, ``v = fy y_d + cy`` (pixel centres at integer coordinates).
:func:`project` equals ``cv2.projectPoints`` and :func:`undistort` equals
``cv2.undistortPoints`` (converged, ``P = K``). Every function is JAX, float64, differentiable
(with respect to points, pose, intrinsics and distortion) and broadcasts over leading dimensions
of the points; the camera's leaves may carry a batch dimension under ``vmap``.
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from occjax.geometry.rotation import so3_exp

Z_MIN = 1e-9  # |depth| floor (m) in the perspective division: finite values and gradients at Z = 0


def _f64(x):
    if not isinstance(x, jax.Array):  # numbers, NumPy: converted by NumPy (an eager op compiles once per process)
        x = np.asarray(x, np.float64)
    return jnp.asarray(x, jnp.float64)


class AbstractDistortion(eqx.Module):
    """Lens distortion on normalised image coordinates: ``distort(x_n) -> x_d``, (..., 2)."""

    @abc.abstractmethod
    def distort(self, xn: Float[Array, "*n 2"]) -> Float[Array, "*n 2"]:
        """Distorted normalised coordinates of undistorted ones."""

    def undistort(self, xd: Float[Array, "*n 2"], n_iter: int = 12) -> Float[Array, "*n 2"]:
        """Inverse of :meth:`distort` by Newton's method from ``x_n = x_d`` (``n_iter`` steps, a
        fixed count so it is jit-able and differentiable; quadratic convergence: 12 steps reach
        machine precision for OpenCV-range lenses, beyond ``cv2.undistortPoints``' default 5
        fixed-point steps)."""
        xd = _f64(xd)
        flat = xd.reshape(-1, 2)

        def newton(x, target):
            def body(_, x):
                J = jax.jacfwd(self.distort)(x)
                return x - jnp.linalg.solve(J, self.distort(x) - target)

            return jax.lax.fori_loop(0, n_iter, body, x)

        return jax.vmap(newton)(flat, flat).reshape(xd.shape)


class NoDistortion(AbstractDistortion):
    """A pinhole lens: ``x_d = x_n``."""

    def distort(self, xn):
        return _f64(xn)

    def undistort(self, xd, n_iter: int = 12):
        return _f64(xd)


class RadialTangential(AbstractDistortion):
    """OpenCV's radial-tangential model (``distCoeffs = (k1, k2, p1, p2, k3)``)::

    r^2 = x^2 + y^2,  g = 1 + k1 r^2 + k2 r^4 + k3 r^6
    x_d = x g + 2 p1 x y + p2 (r^2 + 2 x^2)
    y_d = y g + p1 (r^2 + 2 y^2) + 2 p2 x y
    """

    k1: Float[Array, ""]
    k2: Float[Array, ""]
    p1: Float[Array, ""]
    p2: Float[Array, ""]
    k3: Float[Array, ""]

    def __init__(self, k1=0.0, k2=0.0, p1=0.0, p2=0.0, k3=0.0):
        self.k1, self.k2, self.p1, self.p2, self.k3 = (_f64(v) for v in (k1, k2, p1, p2, k3))

    def distort(self, xn):
        xn = _f64(xn)
        x, y = xn[..., 0], xn[..., 1]
        r2 = x * x + y * y
        g = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3))
        xy = x * y
        xd = x * g + 2.0 * self.p1 * xy + self.p2 * (r2 + 2.0 * x * x)
        yd = y * g + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * xy
        return jnp.stack([xd, yd], -1)

    @property
    def coefficients(self) -> Float[Array, " 5"]:
        """OpenCV ``distCoeffs`` order (k1, k2, p1, p2, k3)."""
        return jnp.stack([self.k1, self.k2, self.p1, self.p2, self.k3], -1)


def distortion_from_coefficients(coeffs) -> AbstractDistortion:
    """OpenCV ``distCoeffs`` (up to 5 numbers; None or all zero: :class:`NoDistortion`)."""
    if coeffs is None:
        return NoDistortion()
    c = [float(v) for v in coeffs]
    if len(c) > 5:
        raise ValueError(f"distortion: only (k1, k2, p1, p2, k3) are modelled, got {len(c)} coefficients")
    if not any(c):
        return NoDistortion()
    return RadialTangential(*c)


class Intrinsics(eqx.Module):
    """Pixel mapping of normalised (distorted) coordinates: fx, fy, cx, cy, skew (px)."""

    fx: Float[Array, ""]
    fy: Float[Array, ""]
    cx: Float[Array, ""]
    cy: Float[Array, ""]
    skew: Float[Array, ""]

    def __init__(self, fx, fy=None, cx=0.0, cy=0.0, skew=0.0):
        self.fx = _f64(fx)
        self.fy = self.fx if fy is None else _f64(fy)
        self.cx, self.cy, self.skew = _f64(cx), _f64(cy), _f64(skew)

    def to_pixels(self, xd: Float[Array, "*n 2"]) -> Float[Array, "*n 2"]:
        x, y = xd[..., 0], xd[..., 1]
        return jnp.stack([self.fx * x + self.skew * y + self.cx, self.fy * y + self.cy], -1)

    def to_normalised(self, uv: Float[Array, "*n 2"]) -> Float[Array, "*n 2"]:
        uv = _f64(uv)
        y = (uv[..., 1] - self.cy) / self.fy
        x = (uv[..., 0] - self.cx - self.skew * y) / self.fx
        return jnp.stack([x, y], -1)

    @property
    def K(self) -> Float[Array, "3 3"]:
        z, o = jnp.zeros_like(self.fx), jnp.ones_like(self.fx)
        return jnp.stack(
            [
                jnp.stack([self.fx, self.skew, self.cx], -1),
                jnp.stack([z, self.fy, self.cy], -1),
                jnp.stack([z, z, o], -1),
            ],
            -2,
        )


class Camera(eqx.Module):
    """Intrinsics and distortion of one camera (leaves may be batched under vmap)."""

    intrinsics: Intrinsics
    distortion: AbstractDistortion = NoDistortion()

    def with_focal(self, f) -> Camera:
        """The same camera with fx = fy = f."""
        f = _f64(f)
        return eqx.tree_at(lambda c: (c.intrinsics.fx, c.intrinsics.fy), self, (f, f))


def pinhole(fx, cx=0.0, cy=0.0, fy=None, skew=0.0, distortion: AbstractDistortion | None = None) -> Camera:
    """A :class:`Camera` from numbers (fy defaults to fx; no distortion unless given)."""
    return Camera(Intrinsics(fx, fy, cx, cy, skew), NoDistortion() if distortion is None else distortion)


def world_to_camera(points_w: Float[Array, "*n 3"], rvec: Float[Array, " 3"], tvec: Float[Array, " 3"]):
    """World points -> camera-frame points (m), ``X_c = R(rvec) X_w + tvec``."""
    return _f64(points_w) @ so3_exp(rvec).T + tvec


def project_camera_points(Xc: Float[Array, "*n 3"], camera: Camera) -> Float[Array, "*n 2"]:
    """Camera-frame points (m) -> pixels; depths with |Z| < :data:`Z_MIN` are clamped to Z_MIN."""
    z = Xc[..., 2:3]
    z = jnp.where(jnp.abs(z) < Z_MIN, Z_MIN, z)
    return camera.intrinsics.to_pixels(camera.distortion.distort(Xc[..., :2] / z))


def project(
    points_w: Float[Array, "*n 3"], rvec: Float[Array, " 3"], tvec: Float[Array, " 3"], camera: Camera
) -> Float[Array, "*n 2"]:
    """World points (m) -> pixels. Equals ``cv2.projectPoints(points, rvec, tvec, K, distCoeffs)``."""
    return project_camera_points(world_to_camera(points_w, rvec, tvec), camera)


def undistort(uv: Float[Array, "*n 2"], camera: Camera) -> Float[Array, "*n 2"]:
    """Pixels of the real (distorted) camera -> pixels of the same camera without distortion.

    Equals ``cv2.undistortPoints(uv, K, distCoeffs, P=K)`` run to convergence."""
    c = camera.intrinsics
    return c.to_pixels(camera.distortion.undistort(c.to_normalised(uv)))


def normalised_rays(uv: Float[Array, "*n 2"], camera: Camera) -> Float[Array, "*n 2"]:
    """Undistorted normalised coordinates ``(X / Z, Y / Z)`` of pixels (``cv2.undistortPoints``, P = None)."""
    return camera.distortion.undistort(camera.intrinsics.to_normalised(uv))

"""Measurement model of one frame for the posterior: the shared model of :mod:`occjax.geometry`
(LED centres through the camera model, IMU roll/pitch, focal prior) in the chart used by emcee.

Parameters ``theta`` (7,) = ``(C (3) m, omega (3) rad, f (1) px)``:

- ``C``: camera centre in world coordinates (m).
- ``omega``: local rotation vector about a reference attitude ``R0_wc`` (camera-to-world, the
  IMU convention of :mod:`occjax.geometry`): ``R_wc(theta) = R0_wc @ so3_exp(omega)``, i.e. a
  perturbation in the camera frame. Estimation code re-centres ``R0_wc`` on the current estimate
  so ``omega`` stays near zero and the chart is well conditioned.
- ``f``: focal length in pixels (``fx = fy = f``); principal point and distortion known (the
  frame's :class:`~occjax.geometry.camera.Camera`).

Observations (all Gaussian, independent; :class:`~occjax.geometry.observations.Observations`):
pixel centres with a per-LED covariance (from the decoder's centre uncertainty), gyroscope/IMU
roll and pitch (``imu_sigma_rad = inf``: no gyroscope), focal prior ``f ~ N(mean, sigma^2)``
(``inf``: flat). The residuals are :func:`occjax.geometry.residual.residuals`.

Priors on ``C`` and yaw are flat; the rotation prior is flat in the local chart ``omega`` (which
differs from the Haar measure by a factor ``1 - |omega|^2/12 + ...``, negligible at the widths
met here). ``obs.mask`` switches LEDs off so problems with different LED counts share one
compiled shape.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp

from occjax import geometry as geo
from occjax.compiled import exported_jit
from occjax.geometry.camera import Camera
from occjax.geometry.observations import Observations, array_module

NDIM = 7


class Frame(eqx.Module):
    """Everything the posterior of one frame needs (a pytree; batch by stacking): the frame's
    ``obs``, its ``camera`` (principal point, distortion; the focal length is ``theta[6]``) and the
    reference attitude ``R0_wc (3, 3)`` of the chart. ``obs.focal_prior_px`` is the focal start
    (with ``obs.focal_sigma_px = inf`` for a flat prior)."""

    obs: Observations
    camera: Camera
    R0_wc: jax.Array

    @property
    def principal_px(self) -> jax.Array:
        return jnp.stack([self.camera.intrinsics.cx, self.camera.intrinsics.cy], -1)


def make_frame(
    uv_px,
    leds_m,
    *,
    sigma_px=1.0,
    principal_px=(0.0, 0.0),
    gyro_rad=(0.0, 0.0),
    sigma_gyro_rad=float("inf"),
    f_prior_px,
    sigma_f_px=float("inf"),
    mask=None,
    R0_wc=None,
    cov_px=None,
    distortion=None,
) -> Frame:
    """Build a :class:`Frame`, validating shapes; ``sigma_px`` may be scalar, (N,) or (N, 2) (per
    axis), or give a per-LED covariance ``cov_px`` (N, 2, 2); ``distortion``: the lens (known).

    ``R0_wc`` defaults to the gyroscope attitude with yaw 0 (only a chart origin; the MAP search
    scans yaw).
    """
    # NumPy for concrete inputs (no eager JAX ops, each a small compilation in a new process)
    xp = array_module(uv_px, leds_m, sigma_px, principal_px, gyro_rad, f_prior_px, mask, R0_wc, cov_px)
    uv = xp.asarray(uv_px, dtype=xp.float64)
    leds = xp.asarray(leds_m, dtype=xp.float64)
    if uv.ndim != 2 or uv.shape[1] != 2:
        raise ValueError(f"uv_px must have shape (N, 2), got {uv.shape}")
    n = uv.shape[0]
    if leds.shape != (n, 3):
        raise ValueError(f"leds_m must have shape ({n}, 3) to match uv_px, got {leds.shape}")
    s = xp.asarray(sigma_px, dtype=xp.float64)
    if s.shape not in ((), (n,), (n, 2)):
        raise ValueError(f"sigma_px must be scalar, ({n},) or ({n}, 2), got {s.shape}")
    if cov_px is None and not bool(xp.all(s > 0)):
        raise ValueError("sigma_px must be positive")
    m = xp.ones(n, bool) if mask is None else xp.asarray(mask)
    if m.shape != (n,):
        raise ValueError(f"mask must have shape ({n},), got {m.shape}")
    g = xp.asarray(gyro_rad, dtype=xp.float64)
    if g.shape != (2,):
        raise ValueError(f"gyro_rad must be (roll, pitch), got shape {g.shape}")
    if R0_wc is None:
        R0_wc = geo.attitude_to_R_wc(g[0], g[1], 0.0) if xp is jnp else _attitude_to_R_wc(g[0], g[1])
    obs = geo.make_observations(
        uv,
        leds,
        m > 0,
        sigma_px=s,
        cov_px=cov_px,
        imu_rp_rad=g,
        imu_sigma_rad=sigma_gyro_rad,
        focal_prior=(f_prior_px, sigma_f_px),
    )
    pp = xp.asarray(principal_px, dtype=xp.float64)
    camera = geo.pinhole(f_prior_px, pp[0], pp[1], distortion=distortion)
    return Frame(obs=obs, camera=camera, R0_wc=xp.asarray(R0_wc, dtype=xp.float64))


@exported_jit(name="uncertainty.model.attitude_to_R_wc")
def _attitude_to_R_wc(roll, pitch):
    return geo.attitude_to_R_wc(roll, pitch, 0.0)


def rotation_wc(theta, R0_wc):
    """Camera-to-world rotation of ``theta`` in the chart about ``R0_wc``: (3, 3)."""
    return R0_wc @ geo.so3_exp(theta[3:6])


def camera_points(theta, leds_m, R0_wc):
    """LED positions in the camera frame (N, 3) m."""
    R_wc = rotation_wc(theta, R0_wc)
    return (leds_m - theta[:3]) @ R_wc


def camera_of(theta, data: Frame) -> Camera:
    """The frame's camera with the focal length of ``theta``."""
    return data.camera.with_focal(theta[6])


def project(theta, data: Frame):
    """Predicted pixel centres (N, 2) of the frame's LEDs (the shared projection)."""
    return geo.project_camera_points(camera_points(theta, data.obs.leds_m, data.R0_wc), camera_of(theta, data))


def residuals(theta, data: Frame):
    """Whitened residual vector (2N + 3,): pixels, gyro roll/pitch, focal prior
    (:func:`occjax.geometry.residual.residuals`).

    ``0.5 * sum(r**2)`` is the negative log posterior up to a constant; masked LEDs and absent
    priors (sigma = inf) contribute zeros.
    """
    R_cw = rotation_wc(theta, data.R0_wc).T
    return geo.residuals(R_cw, theta[:3], camera_of(theta, data), data.obs)


def log_prob(theta, data: Frame):
    """Log posterior (unnormalised) of one ``theta`` (7,); ``-inf`` if an LED is behind the camera
    or ``f <= 0``."""
    r = residuals(theta, data)
    z = camera_points(theta, data.obs.leds_m, data.R0_wc)[:, 2]
    ok = jnp.all((z > 1e-6) | ~data.obs.mask) & (theta[6] > 0)
    lp = -0.5 * jnp.sum(r * r)
    return jnp.where(ok & jnp.isfinite(lp), lp, -jnp.inf)


log_prob_batch = jax.jit(jax.vmap(log_prob, in_axes=(0, None)))
"""Vectorised log posterior: ``thetas (W, 7)`` -> ``(W,)`` (emcee ``vectorize=True``)."""


def recentre(theta, R0_wc):
    """Move the chart origin to ``theta``: returns ``(theta with omega = 0, new R0_wc)``."""
    R = rotation_wc(theta, R0_wc)
    return theta.at[3:6].set(0.0), R


def depth_m(theta, data: Frame):
    """Mean camera-frame depth (optical-axis distance) of the used LEDs (m)."""
    z = camera_points(theta, data.obs.leds_m, data.R0_wc)[:, 2]
    w = data.obs.mask.astype(z.dtype)
    return jnp.sum(z * w) / jnp.sum(w)

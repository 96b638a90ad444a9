"""Measurement model of one frame: LED centres in pixels, gyroscope roll/pitch, focal prior.

Parameters ``theta`` (7,) = ``(C (3) m, omega (3) rad, f (1) px)``:

- ``C``: camera centre in world coordinates (m).
- ``omega``: local rotation vector about a reference attitude ``R0_wc`` (camera-to-world, the
  IMU convention of :mod:`occjax.geometry`): ``R_wc(theta) = R0_wc @ so3_exp(omega)``, i.e. a
  perturbation in the camera frame. Estimation code re-centres ``R0_wc`` on the current estimate
  so ``omega`` stays near zero and the chart is well conditioned.
- ``f``: focal length in pixels (``fx = fy = f``); principal point ``(cx, cy)`` known.

Observations (all Gaussian, independent):

- pixel centres ``u_i (N, 2)`` with per-LED, per-axis sigma ``sigma_px (N, 2)`` (from the
  decoder's centre uncertainty); ``u_i = f * (X_c[:2] / X_c[2]) + c`` with
  ``X_c = R_wc^T (P_i - C)`` (identical to :func:`occjax.geometry.project`);
- gyroscope/IMU roll and pitch (rad) with sigma ``sigma_gyro_rad`` (``inf`` = no gyroscope);
- focal prior ``f ~ N(f_prior_px, sigma_f_px^2)`` (``inf`` = flat).

Priors on ``C`` and yaw are flat; the rotation prior is flat in the local chart ``omega`` (which
differs from the Haar measure by a factor ``1 - |omega|^2/12 + ...``, negligible at the widths
met here). ``mask (N,)`` switches LEDs off so problems with different LED counts share one
compiled shape.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp

from occjax import geometry as camera

NDIM = 7


class FrameData(eqx.Module):
    """Everything the measurement model of one frame needs (a pytree; batch by stacking).

    Shapes: ``uv_px (N, 2)``, ``sigma_px (N, 2)``, ``leds_m (N, 3)``, ``mask (N,)`` (1 = used),
    ``principal_px (2,)``, ``gyro_rad (2,)`` measured (roll, pitch), ``sigma_gyro_rad ()``,
    ``f_prior_px ()``, ``sigma_f_px ()``, ``R0_wc (3, 3)`` reference attitude of the chart.
    """

    uv_px: jax.Array
    sigma_px: jax.Array
    leds_m: jax.Array
    mask: jax.Array
    principal_px: jax.Array
    gyro_rad: jax.Array
    sigma_gyro_rad: jax.Array
    f_prior_px: jax.Array
    sigma_f_px: jax.Array
    R0_wc: jax.Array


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
) -> FrameData:
    """Build a :class:`FrameData`, validating shapes; ``sigma_px`` may be scalar, (N,) or (N, 2).

    ``R0_wc`` defaults to the gyroscope attitude with yaw 0 (only a chart origin; the MAP search
    scans yaw).
    """
    uv = jnp.asarray(uv_px, dtype=jnp.float64)
    leds = jnp.asarray(leds_m, dtype=jnp.float64)
    if uv.ndim != 2 or uv.shape[1] != 2:
        raise ValueError(f"uv_px must have shape (N, 2), got {uv.shape}")
    n = uv.shape[0]
    if leds.shape != (n, 3):
        raise ValueError(f"leds_m must have shape ({n}, 3) to match uv_px, got {leds.shape}")
    s = jnp.asarray(sigma_px, dtype=jnp.float64)
    if s.ndim == 0:
        s = jnp.full((n, 2), s)
    elif s.shape == (n,):
        s = jnp.repeat(s[:, None], 2, axis=1)
    if s.shape != (n, 2):
        raise ValueError(f"sigma_px must be scalar, ({n},) or ({n}, 2), got {s.shape}")
    if not bool(jnp.all(s > 0)):
        raise ValueError("sigma_px must be positive")
    m = jnp.ones(n) if mask is None else jnp.asarray(mask, dtype=jnp.float64)
    if m.shape != (n,):
        raise ValueError(f"mask must have shape ({n},), got {m.shape}")
    g = jnp.asarray(gyro_rad, dtype=jnp.float64)
    if g.shape != (2,):
        raise ValueError(f"gyro_rad must be (roll, pitch), got shape {g.shape}")
    if R0_wc is None:
        R0_wc = camera.attitude_to_R_wc(g[0], g[1], 0.0)
    return FrameData(
        uv_px=uv,
        sigma_px=s,
        leds_m=leds,
        mask=m,
        principal_px=jnp.asarray(principal_px, dtype=jnp.float64),
        gyro_rad=g,
        sigma_gyro_rad=jnp.asarray(sigma_gyro_rad, dtype=jnp.float64),
        f_prior_px=jnp.asarray(f_prior_px, dtype=jnp.float64),
        sigma_f_px=jnp.asarray(sigma_f_px, dtype=jnp.float64),
        R0_wc=jnp.asarray(R0_wc, dtype=jnp.float64),
    )


def rotation_wc(theta, R0_wc):
    """Camera-to-world rotation of ``theta`` in the chart about ``R0_wc``: (3, 3)."""
    return R0_wc @ camera.so3_exp(theta[3:6])


def camera_points(theta, leds_m, R0_wc):
    """LED positions in the camera frame (N, 3) m."""
    R_wc = rotation_wc(theta, R0_wc)
    return (leds_m - theta[:3]) @ R_wc


def project(theta, leds_m, R0_wc, principal_px):
    """Predicted pixel centres (N, 2); same as ``camera.project`` with rvec = log(R_wc^T)."""
    Xc = camera_points(theta, leds_m, R0_wc)
    z = Xc[:, 2:3]
    z_safe = jnp.where(jnp.abs(z) > 1e-9, z, 1e-9)
    return theta[6] * Xc[:, :2] / z_safe + principal_px


def _wrap(a):
    return jnp.arctan2(jnp.sin(a), jnp.cos(a))


def _inv(s):
    return jnp.where(jnp.isfinite(s), 1.0 / s, 0.0)


def residuals(theta, data: FrameData):
    """Whitened residual vector (2N + 3,): pixels, gyro roll/pitch, focal prior.

    ``0.5 * sum(r**2)`` is the negative log posterior up to a constant; masked LEDs and absent
    priors (sigma = inf) contribute zeros.
    """
    uv_hat = project(theta, data.leds_m, data.R0_wc, data.principal_px)
    r_px = (uv_hat - data.uv_px) / data.sigma_px * data.mask[:, None]
    roll, pitch, _ = camera.R_wc_to_attitude(rotation_wc(theta, data.R0_wc))
    ig = _inv(data.sigma_gyro_rad)
    r_g = jnp.stack([_wrap(roll - data.gyro_rad[0]), _wrap(pitch - data.gyro_rad[1])]) * ig
    r_f = ((theta[6] - data.f_prior_px) * _inv(data.sigma_f_px))[None]
    return jnp.concatenate([r_px.reshape(-1), r_g, r_f])


def log_prob(theta, data: FrameData):
    """Log posterior (unnormalised) of one ``theta`` (7,); ``-inf`` if an LED is behind the camera
    or ``f <= 0``."""
    r = residuals(theta, data)
    z = camera_points(theta, data.leds_m, data.R0_wc)[:, 2]
    ok = jnp.all((z > 1e-6) | (data.mask == 0)) & (theta[6] > 0)
    lp = -0.5 * jnp.sum(r * r)
    return jnp.where(ok & jnp.isfinite(lp), lp, -jnp.inf)


log_prob_batch = jax.jit(jax.vmap(log_prob, in_axes=(0, None)))
"""Vectorised log posterior: ``thetas (W, 7)`` -> ``(W,)`` (emcee ``vectorize=True``)."""


def recentre(theta, R0_wc):
    """Move the chart origin to ``theta``: returns ``(theta with omega = 0, new R0_wc)``."""
    R = rotation_wc(theta, R0_wc)
    return theta.at[3:6].set(0.0), R


def depth_m(theta, data: FrameData):
    """Mean camera-frame depth (optical-axis distance) of the used LEDs (m)."""
    z = camera_points(theta, data.leds_m, data.R0_wc)[:, 2]
    return jnp.sum(z * data.mask) / jnp.sum(data.mask)

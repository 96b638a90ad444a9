"""Synthetic frames with known truth (no simulator): project LEDs with
:func:`occjax.geometry.project`, add Gaussian pixel / gyroscope / focal-prior noise.

Used by tests, coverage and the studies. JAX and vmappable over the key.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from occjax import geometry as geo
from occjax.uncertainty.model import Frame


class Truth(eqx.Module):
    """True pose: ``C (3,)`` m, ``R_wc (3, 3)``, ``f ()`` px, ``rpy (3,)`` rad."""

    C: jax.Array
    R_wc: jax.Array
    f: jax.Array
    rpy: jax.Array


def grid_leds(n: int, spacing_m: float = 0.6, height_m: float = 2.5, centre=(0.0, 0.0)) -> np.ndarray:
    """``n`` ceiling LEDs (n, 3) on a near-square grid of pitch ``spacing_m`` at ``height_m``,
    centred on ``centre``; ``n = 3`` gives an L-shape."""
    cols = int(np.ceil(np.sqrt(n)))
    ij = [(k % cols, k // cols) for k in range(n)]
    xy = np.array(ij, dtype=float) * spacing_m
    xy -= xy.mean(0)
    xy += np.asarray(centre, dtype=float)
    return np.column_stack([xy, np.full(n, height_m)])


def make_truth(C, roll=0.0, pitch=0.0, yaw=0.0, f_px=600.0) -> Truth:
    rpy = jnp.array([roll, pitch, yaw], dtype=jnp.float64)
    return Truth(
        C=jnp.asarray(C, dtype=jnp.float64),
        R_wc=geo.attitude_to_R_wc(rpy[0], rpy[1], rpy[2]),
        f=jnp.asarray(f_px, dtype=jnp.float64),
        rpy=rpy,
    )


def noisy_frame(
    key,
    truth: Truth,
    leds_m,
    *,
    sigma_px=1.0,
    sigma_gyro_rad=np.deg2rad(1.0),
    sigma_f_px=30.0,
    principal_px=(400.0, 300.0),
    sigma_led_m=0.0,
    mask=None,
    f_bias_px=0.0,
    gyro_bias_rad=0.0,
    distortion=None,
) -> Frame:
    """One noisy frame of the true pose. Noise: pixels N(0, sigma_px^2) per axis; gyroscope
    roll/pitch N(0, sigma_gyro^2) (+ bias); focal prior mean f + bias + N(0, sigma_f^2); LED map
    coordinates N(0, sigma_led^2) (the estimator sees the perturbed map, the image the true one).
    The model's sigmas are the nominal ones (bias is not modelled); ``distortion``: the lens of the
    camera (known to the model)."""
    leds = jnp.asarray(leds_m, dtype=jnp.float64)
    n = leds.shape[0]
    k1, k2, k3, k4 = jax.random.split(key, 4)
    R_cw = truth.R_wc.T
    pp = jnp.asarray(principal_px, dtype=jnp.float64)
    cam = geo.pinhole(truth.f, pp[0], pp[1], distortion=distortion)
    uv = geo.project(leds, geo.so3_log(R_cw), -R_cw @ truth.C, cam)
    s = jnp.broadcast_to(jnp.asarray(sigma_px, dtype=jnp.float64), (n,))[:, None] * jnp.ones((n, 2))
    uv = uv + s * jax.random.normal(k1, (n, 2))
    sg = jnp.asarray(sigma_gyro_rad, dtype=jnp.float64)
    g = truth.rpy[:2] + gyro_bias_rad + jnp.where(jnp.isfinite(sg), sg, 0.0) * jax.random.normal(k2, (2,))
    sf = jnp.asarray(sigma_f_px, dtype=jnp.float64)
    f0 = truth.f + f_bias_px + jnp.where(jnp.isfinite(sf), sf, 0.0) * jax.random.normal(k3)
    leds_seen = leds + sigma_led_m * jax.random.normal(k4, leds.shape)
    m = jnp.ones(n, bool) if mask is None else jnp.asarray(mask) > 0
    obs = geo.Observations(
        uv_px=uv,
        cov_px=s[:, :, None] * jnp.eye(2) * s[:, None, :],
        leds_m=leds_seen,
        mask=m,
        imu_rp_rad=g,
        imu_sigma_rad=sg,
        focal_prior_px=f0,
        focal_sigma_px=sf,
    )
    return Frame(obs=obs, camera=cam.with_focal(f0), R0_wc=geo.attitude_to_R_wc(g[0], g[1], 0.0))

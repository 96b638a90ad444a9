"""What one frame measured: LED centres with their noise, and the priors that come with the frame.

One container for every solver (joint solver, posterior, Cramer-Rao bound), and one convention:

- noise is always a standard deviation or a covariance, never a weight;
- an LED slot that holds no measurement (padding, or an LED left out of a hypothesis) has
  ``mask`` False; its other entries are finite filler and never reach a residual;
- a prior that is absent has an infinite sigma (``imu_sigma_rad``, ``focal_sigma_px``).

``cov_px`` is the 2x2 covariance of each LED centre (px^2; the decoder's per-LED covariance when
it has one, ``sigma^2 I`` otherwise); residuals are whitened by its Cholesky factor
(:meth:`Observations.whiten`). Leading batch dimensions are allowed on every leaf (stacked frames);
:meth:`Observations.with_mask` restricts a frame to a subset of its LEDs.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float


class Observations(eqx.Module):
    """Shapes (one frame; any leading batch shape ``*b`` when stacked): ``uv_px (N, 2)`` px,
    ``cov_px (N, 2, 2)`` px^2, ``leds_m (N, 3)`` world m, ``mask (N,)`` bool, ``imu_rp_rad (2,)``
    measured (roll, pitch), ``imu_sigma_rad ()`` (inf: no IMU), ``focal_prior_px ()`` and
    ``focal_sigma_px ()`` (inf: no focal prior)."""

    uv_px: Float[Array, "*b n 2"]
    cov_px: Float[Array, "*b n 2 2"]
    leds_m: Float[Array, "*b n 3"]
    mask: Bool[Array, "*b n"]
    imu_rp_rad: Float[Array, "*b 2"]
    imu_sigma_rad: Float[Array, "*b"]
    focal_prior_px: Float[Array, "*b"]
    focal_sigma_px: Float[Array, "*b"]

    @property
    def n_leds(self) -> int:
        """Number of LED slots (padded size), not of valid LEDs."""
        return self.uv_px.shape[-2]

    def whiten(self, e: Float[Array, "*b n 2"]) -> Float[Array, "*b n 2"]:
        """``L^-1 e`` per LED with ``cov = L L^T`` (so the result has unit covariance); 0 where masked."""
        a = jnp.sqrt(self.cov_px[..., 0, 0])
        b = self.cov_px[..., 1, 0] / a
        c = jnp.sqrt(self.cov_px[..., 1, 1] - b * b)
        y0 = e[..., 0] / a
        y1 = (e[..., 1] - b * y0) / c
        return jnp.where(self.mask[..., None], jnp.stack([y0, y1], -1), 0.0)

    def with_mask(self, mask) -> Observations:
        """The same frame with only the LEDs where ``mask`` (and the current mask) are True."""
        return eqx.tree_at(lambda o: o.mask, self, self.mask & jnp.asarray(mask, bool))

    @property
    def imu_weight(self) -> Float[Array, "*b"]:
        """1 / imu_sigma, 0 without an IMU."""
        return _inv(self.imu_sigma_rad)

    @property
    def focal_weight(self) -> Float[Array, "*b"]:
        """1 / focal_sigma, 0 without a focal prior."""
        return _inv(self.focal_sigma_px)


def _inv(s):
    finite = jnp.isfinite(s)
    return jnp.where(finite, 1.0 / jnp.where(finite, s, 1.0), 0.0)


def _sigma_xy(sigma_px, batch, n, xp=jnp):
    """Per-axis sigma (*batch, N, 2) from a scalar, (..., N) per LED or (..., N, 2) per axis."""
    s = xp.asarray(sigma_px, xp.float64)
    if s.ndim >= 2 and s.shape[-2:] == (n, 2):
        return xp.broadcast_to(s, batch + (n, 2))
    return xp.broadcast_to(s, batch + (n,))[..., None] * xp.ones(2)


def array_module(*inputs):
    """``jax.numpy`` when any input is traced (under jit, vmap, grad), else NumPy: concrete inputs
    are prepared without eager JAX operations, each of which compiles a small program in a new
    process (tens of ms apiece)."""
    traced = any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(inputs))
    return jnp if traced else np


def make_observations(
    uv_px,
    leds_m,
    mask=None,
    *,
    sigma_px=1.0,
    cov_px=None,
    imu_rp_rad=None,
    imu_sigma_rad=None,
    focal_prior=None,
) -> Observations:
    """Build :class:`Observations` (any leading batch shape), checking shapes.

    uv_px (..., N, 2) px; leds_m (..., N, 3) or (N, 3) m (broadcast); mask (..., N) bool (None: all).
    Noise: ``cov_px`` (..., N, 2, 2), or ``sigma_px`` scalar / (..., N) / (..., N, 2) (per axis).
    imu_rp_rad (..., 2) with imu_sigma_rad (scalar or (...); inf or None = no IMU);
    focal_prior (mean px, sigma px) or None. LEDs with non-finite centres or positions are masked.
    Leaves are NumPy arrays when every input is concrete, jax arrays when any is traced.
    """
    xp = array_module(uv_px, leds_m, mask, sigma_px, cov_px, imu_rp_rad, imu_sigma_rad, focal_prior)
    uv = xp.asarray(uv_px, xp.float64)
    if uv.ndim < 2 or uv.shape[-1] != 2:
        raise ValueError(f"observations: uv_px must be (..., N, 2) px, got shape {uv.shape}")
    lw = xp.asarray(leds_m, xp.float64)
    if lw.ndim < 2 or lw.shape[-1] != 3 or lw.shape[-2] != uv.shape[-2]:
        raise ValueError(f"observations: leds_m must be (..., N, 3) with N = {uv.shape[-2]}, got {lw.shape}")
    batch, n = uv.shape[:-2], uv.shape[-2]
    lw = xp.broadcast_to(lw, batch + (n, 3))
    m = xp.ones(batch + (n,), bool) if mask is None else xp.broadcast_to(xp.asarray(mask, bool), batch + (n,))
    m = m & xp.all(xp.isfinite(uv), -1) & xp.all(xp.isfinite(lw), -1)
    if cov_px is None:
        sxy = _sigma_xy(sigma_px, batch, n, xp)
        cov = sxy[..., :, None] * xp.eye(2) * sxy[..., None, :]
    else:
        cov = xp.broadcast_to(xp.asarray(cov_px, xp.float64), batch + (n, 2, 2))
    eye = xp.broadcast_to(xp.eye(2), cov.shape)
    cov = xp.where(m[..., None, None], cov, eye)  # finite filler in masked slots
    b = lambda x: xp.broadcast_to(xp.asarray(x, xp.float64), batch)
    if imu_rp_rad is None:
        rp, isig = xp.zeros(batch + (2,)), b(xp.inf)
    else:
        rp = xp.broadcast_to(xp.asarray(imu_rp_rad, xp.float64), batch + (2,))
        isig = b(xp.inf if imu_sigma_rad is None else imu_sigma_rad)
    if focal_prior is None:
        fmean, fsig = b(0.0), b(xp.inf)
    else:
        fmean, fsig = b(focal_prior[0]), b(focal_prior[1])
    return Observations(
        uv_px=xp.where(m[..., None], uv, 0.0),
        cov_px=cov,
        leds_m=xp.where(m[..., None], lw, 0.0),
        mask=m,
        imu_rp_rad=rp,
        imu_sigma_rad=isig,
        focal_prior_px=fmean,
        focal_sigma_px=fsig,
    )

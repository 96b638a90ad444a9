"""Laplace (linearised) covariance at the MAP and the Cramer-Rao bound at the truth.

With whitened residuals ``r(theta)`` (unit-variance Gaussian observations, the priors included
as pseudo-observations) the Gauss-Newton information is ``I(theta) = J^T J`` with
``J = d r / d theta`` (``jax.jacfwd``), i.e. ``J_raw^T Sigma^-1 J_raw`` of the raw model.

- Laplace: ``cov = I(theta_MAP)^-1`` (the Hessian of the negative log posterior without the
  second-order residual term).
- Cramer-Rao: ``cov >= I(theta_true)^-1`` (Fisher information of the Gaussian model at the
  truth; with the Gaussian priors counted this is the Bayesian/Van Trees bound of the linear
  model).

Derived quantities g(theta) get ``G cov G^T`` with ``G = jacfwd(g)``.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from occjax.compiled import exported_jit
from occjax.geometry import crlb as fisher
from occjax.uncertainty.anchors import derived
from occjax.uncertainty.model import Frame, residuals


def information(theta, data: Frame):
    """Gauss-Newton / Fisher information ``J^T J`` (7, 7) at ``theta`` (chart of data.R0_wc)."""
    return fisher.information(residuals, theta, data)


def covariance(theta, data: Frame):
    """``(J^T J)^-1`` (7, 7); NaN-filled when the information is singular (rank < 7)."""
    info = information(theta, data)
    w, V = jnp.linalg.eigh(info)
    ok = w[0] > 1e-12 * jnp.maximum(w[-1], 1e-300)
    cov = (V / jnp.where(ok, w, 1.0)) @ V.T
    return jnp.where(ok, cov, jnp.nan)


def _flat_derived(theta, data, pairs):
    d = derived(theta, data, pairs)
    leaves = [d[k].reshape(-1) for k in ("position", "focal", "depth", "led_distance", "anchor", "pair_range")]
    return jnp.concatenate(leaves)


def _unflatten(vec, n, k):
    sizes = {"position": 3, "focal": 1, "depth": 1, "led_distance": n, "anchor": 3 * k, "pair_range": k}
    out, i = {}, 0
    for key, s in sizes.items():
        out[key] = vec[..., i : i + s]
        i += s
    return out


class Gaussian(eqx.Module):
    """A Gaussian summary: ``mean_theta (7,)``, ``cov_theta (7, 7)`` in the chart of ``R_wc``,
    and for the derived quantities ``mean (D,)``, ``cov (D, D)`` with the layout of
    :func:`occjax.uncertainty.anchors.derived` flattened (``std(name)`` / ``block(name)``)."""

    mean_theta: jax.Array
    cov_theta: jax.Array
    R_wc: jax.Array
    mean: jax.Array
    cov: jax.Array
    n_leds: int = eqx.field(static=True)
    n_pairs: int = eqx.field(static=True)

    def block(self, name):
        """(mean, cov) of one derived quantity, e.g. ``block("position")``."""
        idx = _unflatten(np.arange(self.mean.shape[-1]), self.n_leds, self.n_pairs)[name]
        return self.mean[..., idx], self.cov[..., idx[:, None], idx[None, :]]

    def std(self, name):
        m, c = self.block(name)
        return jnp.sqrt(jnp.diagonal(c, axis1=-2, axis2=-1))


@exported_jit(name="uncertainty.gaussian_at")  # traced once per machine, not per process (occjax.compiled)
def gaussian_at(theta, data: Frame, pairs) -> Gaussian:
    """Linearised Gaussian at ``theta`` (chart of ``data.R0_wc``): Laplace at the MAP, CRLB at the
    truth."""
    cov = covariance(theta, data)
    G = jax.jacfwd(_flat_derived)(theta, data, pairs)
    return Gaussian(
        mean_theta=theta,
        cov_theta=cov,
        R_wc=data.R0_wc,
        mean=_flat_derived(theta, data, pairs),
        cov=G @ cov @ G.T,
        n_leds=data.obs.n_leds,
        n_pairs=pairs.shape[0],
    )


def laplace(data: Frame, map_result, pairs) -> Gaussian:
    """Laplace approximation around a :class:`occjax.uncertainty.map.MapResult`."""
    return gaussian_at(map_result.theta, eqx.tree_at(lambda d: d.R0_wc, data, map_result.R_wc), pairs)


def crlb(data: Frame, C_true, R_wc_true, f_true, pairs) -> Gaussian:
    """Cramer-Rao bound at the true pose (the image data only fix sigma; J does not depend on u)."""
    theta = jnp.concatenate([jnp.asarray(C_true, dtype=jnp.float64), jnp.zeros(3), jnp.asarray(f_true)[None]])
    return gaussian_at(theta, eqx.tree_at(lambda d: d.R0_wc, data, jnp.asarray(R_wc_true)), pairs)

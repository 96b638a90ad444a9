"""The f-depth degeneracy: a camera facing a planar LED layout head-on sees ``f / Z`` only, so
focal length and depth are (anti)correlated; tilt and layout size break it.

Correlation of (f, mean LED depth) from the CRLB covariance (the Fisher information at the truth,
:func:`occjax.uncertainty.crlb`) with a nearly flat focal prior (sigma 10^4 px; exactly flat makes
the head-on case singular), vs roll for several layouts."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from occjax.study.propagation import PRINCIPAL, make_scene, stack
from occjax.uncertainty.anchors import derived
from occjax.uncertainty.laplace import covariance
from occjax.uncertainty.synthetic import noisy_frame

LAYOUTS = {
    "2x2, 0.6 m": dict(n_leds=4, spacing_m=0.6),
    "3x3, 0.6 m": dict(n_leds=9, spacing_m=0.6),
    "2x2, 0.17 m": dict(n_leds=4, spacing_m=0.17),
    "3 LEDs, 0.6 m": dict(n_leds=3, spacing_m=0.6),
}
TILTS_DEG = np.array([0.0, 2.0, 5.0, 10.0, 15.0, 20.0, 30.0, 40.0])


@eqx.filter_jit
def _corr(scenes):
    def one(s):
        from occjax.study.propagation import truth_of

        tr = truth_of(s)
        d = noisy_frame(
            jax.random.PRNGKey(0),
            tr,
            s.leds,
            sigma_px=s.sigma_px,
            sigma_gyro_rad=s.sigma_gyro,
            sigma_f_px=1e4,
            principal_px=PRINCIPAL,
            mask=s.mask,
        )
        d = eqx.tree_at(lambda x: x.R0_wc, d, tr.R_wc)
        th = jnp.concatenate([s.C, jnp.zeros(3), s.f[None]])
        cov = covariance(th, d)
        g = jax.grad(lambda t: derived(t, d, jnp.zeros((1, 2), jnp.int32))["depth"])(th)
        var_f = cov[6, 6]
        var_z = g @ cov @ g
        return (cov[6] @ g) / jnp.sqrt(var_f * var_z), jnp.sqrt(var_f)

    return jax.vmap(one)(scenes)


def correlation_vs_tilt() -> dict:
    """{layout: dict(tilt_deg, corr_f_depth, sigma_f_px)} (nearly flat focal prior)."""
    out = {}
    for name, kw in LAYOUTS.items():
        scenes = stack([make_scene(roll_deg=float(t), offset_xy=(0.0, 0.0), **kw) for t in TILTS_DEG])
        c, sf = _corr(scenes)
        out[name] = dict(tilt_deg=TILTS_DEG, corr_f_depth=np.asarray(c), sigma_f_px=np.asarray(sf))
    return out

"""Where emcee and the Gaussian approximations disagree: at long range and with few LEDs the
posterior of (focal, depth) is skewed and heavy-tailed. Per scene: emcee vs Laplace (at the MAP)
vs CRLB (at the truth) standard deviations, and skewness, excess kurtosis and KS distance of the
emcee marginals against the Laplace Gaussian."""

from __future__ import annotations

import warnings

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from occjax.geometry.ranging import all_pairs
from occjax.study.propagation import PRINCIPAL, make_scene, truth_of
from occjax.uncertainty.diagnostics import marginal_diagnostics
from occjax.uncertainty.laplace import crlb
from occjax.uncertainty.mcmc import ChainWarning, sample_posterior
from occjax.uncertainty.synthetic import noisy_frame


def compare(distances, n_leds_list=(3, 4), sigma_px=2.0, sigma_f_px=60.0, seed=0, max_steps=20000) -> list[dict]:
    """Rows (one per scene) of emcee/Laplace/CRLB sigmas and shape diagnostics for ``focal`` and
    ``depth``."""
    rows = []
    for n in n_leds_list:
        for D in distances:
            s = make_scene(n_leds=n, distance_m=float(D), sigma_px=sigma_px, sigma_f_px=sigma_f_px)
            tr = truth_of(s)
            d = noisy_frame(
                jax.random.PRNGKey(seed),
                tr,
                s.leds,
                sigma_px=s.sigma_px,
                sigma_gyro_rad=s.sigma_gyro,
                sigma_f_px=s.sigma_f,
                principal_px=PRINCIPAL,
                mask=s.mask,
            )
            d = eqx.tree_at(lambda x: x.obs.focal_prior_px, d, tr.f)  # prior centred on the truth: shape only
            pairs = jnp.asarray(all_pairs(s.leds.shape[0]))
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ChainWarning)
                post = sample_posterior(d, seed=seed, start="scan", max_steps=max_steps)
            bound = crlb(d, tr.C, tr.R_wc, tr.f, pairs)
            row = dict(n_leds=n, distance_m=float(D), converged=post.converged, tau_max=float(np.max(post.tau)))
            for q in ("focal", "depth"):
                m, _ = post.laplace.block(q)
                sd_l = float(post.laplace.std(q)[0])
                diag = marginal_diagnostics(post.draws[q], float(m[0]), sd_l)
                row[f"{q}_sd_emcee"] = float(np.std(post.draws[q]))
                row[f"{q}_sd_laplace"] = sd_l
                row[f"{q}_sd_crlb"] = float(bound.std(q)[0])
                for k in ("skew", "excess_kurtosis", "ks"):
                    row[f"{q}_{k}"] = diag[k]
            rows.append(row)
    return rows

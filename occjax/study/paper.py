"""The paper's evaluation re-made on synthetic frames with known truth (Figs. 29, 32, 33).

Set-up (from the paper and the simulator's ``paper-table3`` scenario): 800 x 600 image,
f = 650 px, principal point (399.5, 299.5), LEDs on a 3 m ceiling, camera 2 m below at a random
horizontal offset (uniform +-0.3 m) with a random small tilt (N(0, 3 deg) roll/pitch, uniform
yaw), LED centre noise sigma = 2 px (paper: 1-6 px), gyroscope sigma = 2 deg (paper's ref. [45]),
focal known to a 5 px prior (paper: "calibrated by manual configuration").

- Fig. 29: distance (camera height below the LED plane) from one LED pair 0.17 m apart
  (the paper's two LEDs "17 cm apart"), paper ranging eq. (6) vs the joint MAP.
- Fig. 32: localisation with three reference LEDs (paper pipeline eq. 6-18).
- Fig. 33: with more reference LEDs (4 and 9) and Gaussian weighting: paper pipeline unweighted
  (eq. 18) vs weighted with the posterior eq. (19) weights (Laplace for every trial, emcee for a
  subset) vs the joint solver (:func:`occjax.geometry.solve.solve_batch`).
"""

from __future__ import annotations

import warnings

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from occjax.geometry import solve
from occjax.geometry.paper_pipeline import paper_pipeline
from occjax.geometry.ranging import all_pairs, pair_ranging
from occjax.uncertainty.coverage import map_laplace_batch
from occjax.uncertainty.mcmc import ChainWarning, sample_posterior
from occjax.uncertainty.synthetic import make_truth, noisy_frame

F_PX = 650.0
PP = (399.5, 299.5)
CEILING = 3.0
CAM_Z = 1.0
SIGMA_PX = 2.0
SIGMA_GYRO = np.deg2rad(2.0)
SIGMA_F = 5.0

PAPER_LEDS = np.array([[-0.5, -0.35, CEILING], [0.5, -0.35, CEILING], [-0.5, 0.35, CEILING], [0.5, 0.35, CEILING]])


N_MAX = 9


def layouts():
    g = np.array([[x, y, CEILING] for y in (-0.5, 0.0, 0.5) for x in (-0.5, 0.0, 0.5)])
    return {"3 LEDs": PAPER_LEDS[:3], "4 LEDs": PAPER_LEDS, "9 LEDs": g}


def pad(leds):
    """(n, 3) -> ((N_MAX, 3) padded with copies of LED 0, mask (N_MAX,)); one compilation for all."""
    n = len(leds)
    out = np.concatenate([leds, np.repeat(leds[:1], N_MAX - n, 0)])
    return out, np.r_[np.ones(n), np.zeros(N_MAX - n)]


@jax.jit
def _truths_batch(xy, rp, yaw):
    """Stacked truths (n,) from xy (n, 2) m, roll/pitch (n, 2) rad, yaw (n,) rad (one compiled call)."""
    C = jnp.concatenate([xy, jnp.full((xy.shape[0], 1), CAM_Z)], axis=1)
    return jax.vmap(lambda c, r, y: make_truth(c, r[0], r[1], y, F_PX))(C, rp, yaw)


def _truths(rng, n, half_xy=0.3):
    """``n`` random truths (the study's draw order from ``rng``), stacked along a leading (n,)."""
    xy = rng.uniform(-half_xy, half_xy, (n, 2))
    rp = np.deg2rad(3.0) * rng.standard_normal((n, 2))
    yaw = rng.uniform(-np.pi, np.pi, n)
    return _truths_batch(jnp.asarray(xy), jnp.asarray(rp), jnp.asarray(yaw))


@eqx.filter_jit
def _frames(keys, truths, leds, mask):
    f = lambda k, tr: noisy_frame(
        k, tr, leds, sigma_px=SIGMA_PX, sigma_gyro_rad=SIGMA_GYRO, sigma_f_px=SIGMA_F, principal_px=PP, mask=mask
    )
    return jax.vmap(f)(keys, truths)


def _map_and_weights(frames, pairs):
    theta, ok, _, _, w = map_laplace_batch(frames, pairs)
    return theta, ok, w


@jax.jit
def _paper_vmap(uv, rp, leds, mask, weights=None):
    """The paper pipeline over frames: uv (T, N_MAX, 2) px, rp (T, 2) rad, weights None or (T, P)."""

    def one(uv, g, w):
        return paper_pipeline(uv, leds, mask > 0, F_PX, g[0], g[1], PP[0], PP[1], weights=w)

    if weights is None:
        return jax.vmap(lambda uv, g: one(uv, g, None))(uv, rp)
    return jax.vmap(one)(uv, rp, weights)


def _paper_batch(frames, leds, mask, weights=None):
    r = _paper_vmap(frames.obs.uv_px, frames.obs.imu_rp_rad, jnp.asarray(leds), jnp.asarray(mask), weights)
    return np.asarray(r.position_m), np.asarray(r.status)


@jax.jit
def _pair_ranging_vmap(A, B, uv, rp):
    """Eq. (6) ranging of LEDs 0 and 1 per frame: uv (T, N_MAX, 2) px, rp (T, 2) rad -> h (T,) m."""
    return jax.vmap(lambda u, g: pair_ranging(A, B, u[0], u[1], F_PX, PP[0], PP[1], g[0], g[1]).h)(uv, rp)


def distance_errors(n_trials: int, seed: int = 0) -> dict:
    """Fig. 29: |h_est - h_true| (m) for the paper's eq. (6) ranging and the joint MAP, two LEDs
    0.17 m apart, ``n_trials`` frames (camera within +-0.1 m of the pair)."""
    rng = np.random.default_rng(seed)
    leds2 = np.array([[-0.085, 0.0, CEILING], [0.085, 0.0, CEILING]])
    leds, mask = pad(leds2)
    trs = _truths(rng, n_trials, 0.1)
    keys = jax.random.split(jax.random.PRNGKey(seed), n_trials)
    fr = _frames(keys, trs, jnp.asarray(leds), jnp.asarray(mask))
    h_true = CEILING - CAM_Z
    h = _pair_ranging_vmap(jnp.asarray(leds2[0]), jnp.asarray(leds2[1]), fr.obs.uv_px, fr.obs.imu_rp_rad)
    theta, ok, _ = _map_and_weights(fr, jnp.asarray(all_pairs(N_MAX)))
    e_joint = np.where(np.asarray(ok), np.abs(CEILING - np.asarray(theta[:, 2]) - h_true), np.nan)
    return {"paper_eq6": np.abs(np.asarray(h) - h_true), "joint_map": e_joint}


def localization_errors(n_trials: int, n_emcee: int, seed: int = 0) -> dict:
    """Figs. 32-33: 3-D position errors (m) per layout and method; the first ``n_emcee`` trials
    per layout also get emcee weights (``emcee_weighted``, NaN elsewhere)."""
    rng = np.random.default_rng(seed)
    pairs = jnp.asarray(all_pairs(N_MAX))
    out = {}
    for li, (name, leds0) in enumerate(layouts().items()):
        leds, mask = pad(leds0)
        trs = _truths(rng, n_trials)
        keys = jax.random.split(jax.random.PRNGKey(1000 * seed + li), n_trials)
        fr = _frames(keys, trs, jnp.asarray(leds), jnp.asarray(mask))
        C = np.asarray(trs.C)
        err = lambda pos, st, C=C: np.where(st == 0, np.linalg.norm(pos - C[: len(pos)], axis=1), np.nan)
        res = {"paper": err(*_paper_batch(fr, leds, mask))}
        _, _, w = _map_and_weights(fr, pairs)
        res["laplace_weighted"] = err(*_paper_batch(fr, leds, mask, w))
        e_em = np.full(n_trials, np.nan)
        for t in range(min(n_emcee, n_trials)):
            d = jax.tree_util.tree_map(lambda a, t=t: a[t], fr)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ChainWarning)
                post = sample_posterior(d, seed=t, start="scan")
            wt = np.nan_to_num(post.weights, nan=0.0)
            rp = d.obs.imu_rp_rad
            p = paper_pipeline(d.obs.uv_px, leds, mask > 0, F_PX, rp[0], rp[1], PP[0], PP[1], weights=wt)
            if int(p.status) == 0:
                e_em[t] = float(np.linalg.norm(np.asarray(p.position_m) - C[t]))
        res["emcee_weighted"] = e_em
        sol = solve.solve_batch(
            np.asarray(fr.obs.uv_px),
            leds,
            np.broadcast_to(mask > 0, (n_trials, N_MAX)),
            focal_prior=(F_PX, SIGMA_F),
            focal_init_px=F_PX,
            imu_rp=np.asarray(fr.obs.imu_rp_rad),
            imu_sigma_rad=SIGMA_GYRO,
            pixel_sigma=SIGMA_PX,
            cx=PP[0],
            cy=PP[1],
        )
        res["joint"] = err(np.asarray(sol.position_m), np.asarray(sol.status))
        out[name] = res
    return out

"""Error propagation through the whole chain (noisy inputs -> MAP pose -> camera position), three
ways on the same scene:

- Monte Carlo: ``vmap`` over trials of (noisy frame -> :func:`occjax.uncertainty.map_estimate`);
  RMS of the 3-D position error.
- First order: the estimator's implicit derivative ``D = -(J_t^T J_t)^-1 J_t^T J_y`` (both by
  ``jax.jacfwd`` of the whitened residuals at the truth, ``t`` = pose/focal, ``y`` = every noisy
  input: pixels, LED map, gyroscope, focal prior), ``cov = D Sigma_y D^T``; RMS = sqrt(trace).
  LED map noise is *not* in the estimator's weights (it trusts the map), as in practice.
- CRLB: Fisher information of the extended parameter ``(theta, LED positions)`` with the LED map
  observed with its noise, position block of the inverse. Equal to first order when the
  estimator's weights are the true ones (no LED noise).

A :class:`Scene` is padded to ``N_MAX`` LEDs with a mask so one compilation serves all sweeps.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from occjax import geometry as geo
from occjax.compiled import exported_jit
from occjax.uncertainty.map import map_estimate
from occjax.uncertainty.model import Frame, residuals
from occjax.uncertainty.synthetic import Truth, grid_leds, noisy_frame

N_MAX = 9
PRINCIPAL = (400.0, 300.0)  # 800 x 600 image, as the paper's 600 x 800 set-up


class Scene(eqx.Module):
    """One operating point (all arrays; stack along a leading axis for sweeps).

    ``leds (N_MAX, 3)``, ``mask (N_MAX,)``, ``C (3,)``, ``rpy (3,)`` rad, ``f`` px, noise sigmas
    ``sigma_px``, ``sigma_gyro`` rad, ``sigma_f`` px (focal prior), ``sigma_led`` m."""

    leds: jax.Array
    mask: jax.Array
    C: jax.Array
    rpy: jax.Array
    f: jax.Array
    sigma_px: jax.Array
    sigma_gyro: jax.Array
    sigma_f: jax.Array
    sigma_led: jax.Array


BASE = dict(
    n_leds=4,
    spacing_m=0.6,
    ceiling_m=2.5,
    distance_m=2.0,
    offset_xy=(0.15, 0.1),
    roll_deg=5.0,
    pitch_deg=-3.0,
    yaw_deg=20.0,
    f_px=600.0,
    sigma_px=2.0,
    sigma_gyro_deg=2.0,
    sigma_f_px=10.0,
    sigma_led_m=0.0,
)
"""Baseline: 2 x 2 LEDs 0.6 m apart on a 2.5 m ceiling, camera 2 m below, f = 600 px, 2 px
centre noise (paper: 1-6 px), 2 deg gyroscope (paper's ref. [45]), 10 px focal prior."""


def make_scene(**kw) -> Scene:
    """Scene from :data:`BASE` overridden by ``kw`` (same keys)."""
    p = {**BASE, **kw}
    n = int(p["n_leds"])
    leds = np.zeros((N_MAX, 3))
    leds[:n] = grid_leds(n, p["spacing_m"], p["ceiling_m"])
    leds[n:] = leds[0]
    mask = np.r_[np.ones(n), np.zeros(N_MAX - n)]
    C = np.r_[p["offset_xy"], p["ceiling_m"] - p["distance_m"]]
    rpy = np.deg2rad([p["roll_deg"], p["pitch_deg"], p["yaw_deg"]])
    a = lambda x: jnp.asarray(x, dtype=jnp.float64)
    return Scene(
        a(leds),
        a(mask),
        a(C),
        a(rpy),
        a(p["f_px"]),
        a(p["sigma_px"]),
        a(np.deg2rad(p["sigma_gyro_deg"])),
        a(p["sigma_f_px"]),
        a(p["sigma_led_m"]),
    )


def stack(scenes) -> Scene:
    return jax.tree_util.tree_map(lambda *a: jnp.stack(a), *scenes)


def truth_of(s: Scene) -> Truth:
    return Truth(C=s.C, R_wc=geo.attitude_to_R_wc(s.rpy[0], s.rpy[1], s.rpy[2]), f=s.f, rpy=s.rpy)


def _frame(key, s: Scene) -> Frame:
    d = noisy_frame(
        key,
        truth_of(s),
        s.leds,
        sigma_px=s.sigma_px,
        sigma_gyro_rad=s.sigma_gyro,
        sigma_f_px=s.sigma_f,
        principal_px=PRINCIPAL,
        sigma_led_m=s.sigma_led,
        mask=s.mask,
    )
    return d


def _clean_frame(s: Scene) -> Frame:
    """Noise-free frame at the truth (chart origin = true attitude)."""
    tr = truth_of(s)
    d = _frame(jax.random.PRNGKey(0), eqx.tree_at(lambda x: (x.sigma_px, x.sigma_led), s, (0.0 * s.sigma_px, 0.0)))
    d = eqx.tree_at(lambda x: (x.obs.imu_rp_rad, x.obs.focal_prior_px, x.R0_wc), d, (tr.rpy[:2], tr.f, tr.R_wc))
    cov = jnp.broadcast_to(jnp.eye(2) * s.sigma_px**2, d.obs.cov_px.shape)
    return eqx.tree_at(lambda x: x.obs.cov_px, d, cov)


def monte_carlo_errors(key, s: Scene, n_trials: int):
    """Position errors (T, 3) m of the MAP over ``n_trials`` noisy frames, and ok flags (T,)."""

    def one(k):
        d = _frame(k, s)
        m = map_estimate(d)
        return m.theta[:3] - s.C, m.ok

    return jax.vmap(one)(jax.random.split(key, n_trials))


def _theta_true(s):
    return jnp.concatenate([s.C, jnp.zeros(3), s.f[None]])


def first_order_cov(s: Scene):
    """First-order covariance (3, 3) of the MAP camera position (see module doc)."""
    d0 = _clean_frame(s)
    th = _theta_true(s)

    def r(theta, uv, leds, gyro, f0):
        d = eqx.tree_at(
            lambda x: (x.obs.uv_px, x.obs.leds_m, x.obs.imu_rp_rad, x.obs.focal_prior_px), d0, (uv, leds, gyro, f0)
        )
        return residuals(theta, d)

    o = d0.obs
    y = (o.uv_px, o.leds_m, o.imu_rp_rad, o.focal_prior_px)
    Jt = jax.jacfwd(r)(th, *y)
    Jy = jax.jacfwd(r, argnums=(1, 2, 3, 4))(th, *y)
    Jy = jnp.concatenate([j.reshape(j.shape[0], -1) for j in Jy], axis=1)
    m = s.mask
    var_y = jnp.concatenate(
        [
            jnp.repeat(m, 2) * s.sigma_px**2,
            jnp.repeat(m, 3) * s.sigma_led**2,
            jnp.full(2, jnp.where(jnp.isfinite(s.sigma_gyro), s.sigma_gyro, 0.0) ** 2),
            jnp.where(jnp.isfinite(s.sigma_f), s.sigma_f, 0.0)[None] ** 2,
        ]
    )
    D = -jnp.linalg.solve(Jt.T @ Jt, Jt.T @ Jy)
    Dc = D[:3]
    return (Dc * var_y) @ Dc.T


def crlb_cov(s: Scene):
    """CRLB (3, 3) of the camera position with the LED map as noisy nuisance parameters."""
    d0 = _clean_frame(s)
    th = _theta_true(s)
    sl = jnp.maximum(s.sigma_led, 1e-9)

    def r_ext(phi):
        theta, leds = phi[:7], phi[7:].reshape(-1, 3)
        d = eqx.tree_at(lambda x: x.obs.leds_m, d0, leds)
        r_map = ((leds - d0.obs.leds_m) / sl * s.mask[:, None]).reshape(-1)
        return jnp.concatenate([residuals(theta, d), r_map])

    phi = jnp.concatenate([th, d0.obs.leds_m.reshape(-1)])
    J = jax.jacfwd(r_ext)(phi)
    info = J.T @ J
    # masked LEDs contribute nothing: give them unit information so the inverse exists
    pad = jnp.concatenate([jnp.zeros(7), jnp.repeat(1.0 - s.mask, 3)])
    cov = jnp.linalg.inv(info + jnp.diag(pad))
    return cov[:3, :3]


@exported_jit(static_argnames=("n_trials",), name="study.propagation.sweep")
def sweep(key, scenes: Scene, n_trials: int):
    """For stacked scenes (S,): MC errors (S, T, 3), ok (S, T), first-order cov (S, 3, 3), CRLB
    cov (S, 3, 3)."""
    keys = jax.random.split(key, scenes.C.shape[0])
    err, ok = jax.vmap(lambda k, s: monte_carlo_errors(k, s, n_trials))(keys, scenes)
    return err, ok, jax.vmap(first_order_cov)(scenes), jax.vmap(crlb_cov)(scenes)


def rms3(err, ok):
    """RMS 3-D error over ok trials: (S, T, 3), (S, T) -> (S,)."""
    e2 = np.sum(np.asarray(err) ** 2, -1)
    okn = np.asarray(ok)
    return np.sqrt(np.sum(np.where(okn, e2, 0.0), -1) / np.maximum(okn.sum(-1), 1))


SWEEPS = {
    "pixel_noise": ("sigma_px", [0.25, 0.5, 1.0, 2.0, 4.0, 6.0], "LED centre noise sigma (px)"),
    "focal_error": ("sigma_f_px", [1.0, 3.0, 10.0, 30.0, 100.0, 300.0], "focal prior sigma (px)"),
    "gyro_error": ("sigma_gyro_deg", [0.1, 0.3, 1.0, 2.0, 5.0, 10.0], "gyroscope roll/pitch sigma (deg)"),
    "led_coordinate_error": ("sigma_led_m", [0.0, 0.002, 0.005, 0.01, 0.02, 0.05], "LED map sigma (m)"),
    "distance": ("distance_m", [0.5, 1.0, 1.5, 2.0, 3.0, 4.0], "camera distance below the LED plane (m)"),
    "n_leds": ("n_leds", [3, 4, 5, 6, 8, 9], "number of LEDs"),
    "tilt": ("roll_deg", [0.0, 5.0, 10.0, 20.0, 30.0, 40.0], "camera roll (deg)"),
    "led_separation": ("spacing_m", [0.17, 0.3, 0.45, 0.6, 0.9, 1.2], "LED spacing (m)"),
}
"""name -> (BASE key, values, axis label)."""


def run_sweeps(key, n_trials: int, names=None) -> dict:
    """All (or ``names``) sweeps -> {name: dict(values, label, mc_rms, first_order_rms, crlb_rms,
    ok_fraction)} (metres)."""
    out = {}
    names = list(SWEEPS) if names is None else names
    for i, name in enumerate(names):
        k, vals, label = SWEEPS[name]
        scenes = stack([make_scene(**{k: v}) for v in vals])
        err, ok, fo, cr = sweep(jax.random.fold_in(key, i), scenes, n_trials)
        out[name] = dict(
            values=np.asarray(vals, dtype=float),
            label=label,
            mc_rms=rms3(err, ok),
            first_order_rms=np.sqrt(np.trace(np.asarray(fo), axis1=1, axis2=2)),
            crlb_rms=np.sqrt(np.trace(np.asarray(cr), axis1=1, axis2=2)),
            ok_fraction=np.asarray(ok).mean(-1),
        )
    return out

"""The simulator's own LED outline centres as solver observations (tests and studies of the
solvers that need noise-free data with known truth, without the decoder)."""

from __future__ import annotations

import numpy as np


def outline_observations(sim, n_frames: int, max_leds: int = 8) -> dict:
    """Per frame the first ``max_leds`` visible, uncut OCC LEDs of ``sim`` (an
    :class:`occjax.sim.simulation.Simulation`): uv (F, N, 2) px the rendered rim ellipses' centres
    (``truth_leds.csv``'s ``ellipse_u_px, ellipse_v_px``), world (F, N, 3) m, mask (F, N) bool,
    radius (F, N) m the discs' radii."""
    from occjax.sim.render import led_truth

    F, N = n_frames, max_leds
    uv, world, mask, radius = np.zeros((F, N, 2)), np.zeros((F, N, 3)), np.zeros((F, N), bool), np.zeros((F, N))
    leds = [led for led in sim.scene.leds if led.kind == "occ"]
    for i in range(F):
        k = 0
        for led in leds:
            t = led_truth(led, sim.camera, sim.pose_arg(i), sim.t_frame(i), i)
            if t["visible"] and not t["cut_by_border"] and k < N:
                uv[i, k] = t["ellipse_u_px"], t["ellipse_v_px"]
                world[i, k], mask[i, k], radius[i, k] = led.position_m, True, led.diameter_m / 2
                k += 1
    return dict(uv=uv, world=world, mask=mask, radius=radius)


def noisy_outlines(scenario: str, n: int, N: int, sigma_px: float, seed: int):
    """The simulator's outline centres of ``scenario`` (n frames, N LED slots) + ``sigma_px``
    Gaussian noise: (simulation, observations, noisy centres (n, N, 2) px, the rng for more draws)."""
    from occjax.sim.simulation import Simulation

    sim = Simulation(scenario, n_frames=n, seed=seed)
    obs = outline_observations(sim, n, N)
    rng = np.random.default_rng(seed)
    return sim, obs, obs["uv"] + sigma_px * rng.normal(0, 1, obs["uv"].shape), rng


def still_camera_with_outliers(sigma_px: float = 0.05, n: int = 40, N: int = 8, seed: int = 5):
    """paper-table3 (n frames of 4 LEDs), outline centres + ``sigma_px`` noise, one LED of every
    other frame pushed (2.0, -1.5) px off (gross), and the recording model's common arguments
    (per-frame starts from ``solve_batch``, static motion, an IMU with 0.3 deg noise):
    (simulation, observations, clean uv, uv with outliers, outlier mask (n, N), common kwargs)."""
    import jax.numpy as jnp

    from occjax.geometry.rotation import so3_exp
    from occjax.geometry.solve import solve_batch

    sim, obs, uv, rng = noisy_outlines("paper-table3", n, N, sigma_px, seed)
    cam, tr, mask = sim.camera, sim.trajectory, obs["mask"]
    bad = np.zeros_like(mask)
    for i in range(0, n, 2):
        bad[i, np.flatnonzero(mask[i])[i % 4]] = True
    uv_bad = uv + np.where(bad[..., None], np.array([2.0, -1.5]), 0.0)
    init = solve_batch(uv, obs["world"], mask, focal_px=cam.fx, pixel_sigma=sigma_px, cx=cam.cx, cy=cam.cy)
    common = dict(
        radius_m=obs["radius"], R0=np.asarray(so3_exp(jnp.asarray(init.rvec))), C0=np.asarray(init.position_m),
        t_s=sim.t_frames, focal_px=cam.fx, cx=cam.cx, cy=cam.cy, motion="static",
        imu=np.stack([tr.roll, tr.pitch, tr.yaw], -1) + rng.normal(0, 0.3 * np.pi / 180, (n, 3)),
        imu_has=np.ones((n, 2), bool),
    )  # fmt: skip
    return sim, obs, uv, uv_bad, bad, common

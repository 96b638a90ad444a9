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

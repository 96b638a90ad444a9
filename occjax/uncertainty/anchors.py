"""Quantities derived from ``theta``: camera->LED distances and the paper's per-pair anchors.

The paper (eq. 12-15) turns every LED pair (A, B) into one trilateration anchor: I_E is the
foot of the perpendicular from the principal point I_G onto the image line I_A I_B; E is the
point of the world line AB that images to I_E; the range is EF = |E - F| with F the camera
centre. Here that is a function of ``theta`` (using the *model-predicted* image points, so the
posterior over ``theta`` induces a posterior over E and EF):

- the image line point ``I_E = a + s (b - a)``, ``s = (p - a).(b - a) / |b - a|^2``;
- perspective maps the image parameter ``s`` to the world parameter
  ``lam = s z_A / (z_B (1 - s) + s z_A)`` (``z`` = camera-frame depths) and
  ``E = A + lam (B - A)``.

Definitions used for eq. (19), per pair k = (i, j):

- ``sigma_distance_k``: posterior standard deviation of the paper's range EF = |E_k - C|
  (3-D, metres);
- ``sigma_x_k``, ``sigma_y_k``: posterior standard deviations of the world x and y coordinates
  of the anchor E_k (metres; E moves along AB as the pose changes);
- ``w_k = 1 / sqrt(sigma_distance_k^2 + sigma_x_k^2 + sigma_y_k^2)``.

Per-LED camera->LED distances ``|P_i - C|`` are reported as well.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from occjax import geometry as geo
from occjax.compiled import exported_jit
from occjax.uncertainty.model import camera_points, depth_m


def foot_points(theta, data, pairs):
    """Paper anchors E (K, 3) m for ``pairs (K, 2)`` (constructed in the undistorted image, where
    the paper's straight lines are straight)."""
    leds = data.obs.leds_m
    Xc = camera_points(theta, leds, data.R0_wc)
    pp = data.principal_px
    uv = geo.project_camera_points(Xc, geo.pinhole(theta[6], pp[0], pp[1]))
    z = Xc[:, 2]
    ia, ib = pairs[:, 0], pairs[:, 1]
    a, b = uv[ia], uv[ib]
    ab = b - a
    s = jnp.sum((pp - a) * ab, -1) / jnp.sum(ab * ab, -1)
    za, zb = z[ia], z[ib]
    lam = s * za / (zb * (1.0 - s) + s * za)
    A, B = leds[ia], leds[ib]
    return A + lam[:, None] * (B - A)


def derived(theta, data, pairs):
    """Dict of derived quantities of one ``theta``:

    ``position (3,)``, ``focal ()``, ``depth ()`` (mean LED depth, m), ``led_distance (N,)``,
    ``anchor (K, 3)`` (E), ``pair_range (K,)`` (|E - C|).
    """
    C = theta[:3]
    E = foot_points(theta, data, pairs)
    return {
        "position": C,
        "focal": theta[6],
        "depth": depth_m(theta, data),
        "led_distance": jnp.linalg.norm(data.obs.leds_m - C, axis=-1),
        "anchor": E,
        "pair_range": jnp.linalg.norm(E - C, axis=-1),
    }


@exported_jit(name="uncertainty.derived_batch")  # traced once per machine, not per process (occjax.compiled)
def _derived_vmap(thetas, data, pairs):
    return jax.vmap(derived, in_axes=(0, None, None))(thetas, data, pairs)


def derived_batch(thetas, data, pairs, chunk: int = 4096):
    """:func:`derived` over samples ``thetas (M, 7)``; every leaf gains a leading M axis.

    Jitted, evaluated in fixed chunks (the last one padded) so any M reuses one compilation."""
    xp = geo.array_module(thetas, data, pairs)  # NumPy around the jitted call when not traced
    thetas = xp.asarray(thetas)
    m = thetas.shape[0]
    n_chunks = max(1, -(-m // chunk))
    pad = xp.concatenate([thetas, xp.broadcast_to(thetas[:1], (n_chunks * chunk - m, thetas.shape[1]))])
    outs = [_derived_vmap(pad[i * chunk : (i + 1) * chunk], data, xp.asarray(pairs)) for i in range(n_chunks)]
    return jax.tree_util.tree_map(lambda *a: xp.concatenate([xp.asarray(x) for x in a])[:m], *outs)

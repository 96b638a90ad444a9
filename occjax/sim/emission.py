"""Radiance across an LED's disc (its emission profile), normalised to the disc's mean.

A profile ``p(rho)`` of the normalised radius ``rho = r / R`` in [0, 1] multiplies the LED's
radiance at each point of the disc. Every profile has an area mean of one,
``int_0^1 p(rho) 2 rho d(rho) = 1``, so the LED's total flux, and hence its line-of-sight signal
(paper eq. 27), is that of the uniform disc: only where on the disc the light leaves changes.

- ``uniform``: p = 1 (a perfect diffuser; the default).
- ``dome``: ``p = (1 - d rho^2) / (1 - d / 2)``; the rim is ``1 - d`` of the centre (a domed
  diffuser, or LEDs behind a diffuser too thin to flatten them).
- ``hotspot``: ``p = (1 + h g) / (1 + h gbar)`` with ``g = exp(-rho^2 / (2 s^2))`` and its area
  mean ``gbar = 2 s^2 (1 - exp(-1 / (2 s^2)))``: a bright central spot (a bare LED die seen
  through a weak diffuser) of relative width ``s`` and peak ``h`` above the floor.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

PROFILES = ("uniform", "dome", "hotspot")


@dataclasses.dataclass(frozen=True)
class EmissionProfile:
    """kind: one of :data:`PROFILES`. depth: dome depth d in [0, 1]. spot_gain: hot-spot peak h >= 0
    (relative to the floor). spot_sigma: hot-spot width s in units of the disc radius (> 0)."""

    kind: str = "uniform"
    depth: float = 0.3
    spot_gain: float = 2.0
    spot_sigma: float = 0.25

    def __post_init__(self):
        if self.kind not in PROFILES:
            raise ValueError(f"emission profile must be one of {PROFILES}, got {self.kind!r}")
        if not 0.0 <= self.depth <= 1.0:
            raise ValueError(f"dome depth must be in [0, 1], got {self.depth}")
        if not (self.spot_gain >= 0.0 and self.spot_sigma > 0.0):
            raise ValueError("hot-spot gain must be >= 0 and its sigma > 0")

    def radiance(self, rho2):
        """Relative radiance p at squared normalised radius ``rho2`` (array, 0..1); area mean 1."""
        rho2 = np.asarray(rho2, dtype=np.float64)
        if self.kind == "uniform":
            return np.ones_like(rho2)
        if self.kind == "dome":
            return (1.0 - self.depth * rho2) / (1.0 - 0.5 * self.depth)
        s2 = self.spot_sigma**2
        gbar = 2.0 * s2 * (1.0 - math.exp(-0.5 / s2))
        return (1.0 + self.spot_gain * np.exp(-0.5 * rho2 / s2)) / (1.0 + self.spot_gain * gbar)

    def describe(self) -> dict:
        if self.kind == "uniform":
            return {"kind": "uniform"}
        if self.kind == "dome":
            return {"kind": "dome", "depth": self.depth}
        return {"kind": "hotspot", "spot_gain": self.spot_gain, "spot_sigma": self.spot_sigma}

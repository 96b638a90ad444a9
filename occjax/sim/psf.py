"""Veiling glare: the long-tailed part of a lens's point-spread function.

A real lens spreads a few per cent of the light it images far beyond the diffraction/defocus
core: scatter in the glass and coatings, reflections between the elements and off the sensor, dust.
Photographs of bright LEDs at night show it as a halo several disc radii wide. The PSF here is

    PSF(r) = (1 - fraction) * Gaussian_core(r; psf_sigma_px) + fraction * T(r),
    T(r) ~ (1 + (r / r0_px)^2)^(-power / 2)   for r <= radius_px, else 0,   sum T = 1,

a Lorentzian-like (Moffat) tail that falls as ``r^-power`` beyond ``r0_px``. The tail is truncated
at ``radius_px`` and renormalised there, so the PSF's total energy is exactly one (the light the
truncation would drop is kept inside the support; with ``power >= 3`` that is a small share).

Because a rolling-shutter line integrates the scene over its own exposure window, all LED light
that reaches line n, on the disc or scattered into the halo, was emitted during that window. The
halo therefore carries each line's modulation exactly like the disc: the renderer convolves each
LED's instantaneous (unmodulated) image with the PSF, then gates every line in time.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import cv2
import numpy as np


@dataclasses.dataclass(frozen=True)
class GlarePSF:
    """fraction: share of the PSF's energy in the tail (0..1). r0_px: tail core radius (px).
    power: the tail falls as r^-power beyond r0 (> 2 for a finite-energy tail). radius_px: support
    of the tail (px); light is neither added nor lost by the truncation (renormalised)."""

    fraction: float = 0.03
    r0_px: float = 20.0
    power: float = 3.0
    radius_px: int = 300

    def __post_init__(self):
        if not 0.0 <= self.fraction < 1.0:
            raise ValueError(f"glare fraction must be in [0, 1), got {self.fraction}")
        if not (self.r0_px > 0 and self.power > 2 and self.radius_px >= 1):
            raise ValueError("glare needs r0_px > 0, power > 2 and radius_px >= 1")
        object.__setattr__(self, "radius_px", int(self.radius_px))

    def tail(self, r):
        """Unnormalised tail profile at radius r (px)."""
        return (1.0 + (np.asarray(r, dtype=np.float64) / self.r0_px) ** 2) ** (-0.5 * self.power)

    def kernel(self) -> np.ndarray:
        """The tail T on a (2 R + 1, 2 R + 1) pixel grid (R = radius_px), summing to one."""
        return _kernel(self)

    def encircled_energy(self, r) -> np.ndarray:
        """Share of the tail's energy within radius r (continuous tail, truncated at radius_px)."""
        R = self.radius_px

        def cum(x):  # int_0^x 2 pi r (1 + r^2/r0^2)^(-p/2) dr
            a = 1.0 - 0.5 * self.power
            return math.pi * self.r0_px**2 * ((1.0 + (np.minimum(x, R) / self.r0_px) ** 2) ** a - 1.0) / a

        return cum(np.asarray(r, dtype=np.float64)) / cum(float(R))

    def convolve(self, image: np.ndarray) -> np.ndarray:
        """Full linear convolution of ``image`` (h, w) with the tail: (h + 2R, w + 2R), by FFT. The
        output pixel (i, j) lies at input pixel (i - R, j - R)."""
        h, w = image.shape
        R = self.radius_px
        H, W = cv2.getOptimalDFTSize(h + 2 * R), cv2.getOptimalDFTSize(w + 2 * R)
        out = np.fft.irfft2(np.fft.rfft2(image, (H, W)) * _kernel_fft(self, H, W), (H, W))
        return out[: h + 2 * R, : w + 2 * R]

    def describe(self) -> dict:
        return {"fraction": self.fraction, "r0_px": self.r0_px, "power": self.power, "radius_px": self.radius_px}


@functools.lru_cache(maxsize=8)
def _kernel(glare: GlarePSF) -> np.ndarray:
    R = glare.radius_px
    y, x = np.mgrid[-R : R + 1, -R : R + 1]
    r = np.hypot(x, y)
    k = np.where(r <= R, glare.tail(r), 0.0)
    k /= k.sum()
    k.setflags(write=False)
    return k


@functools.lru_cache(maxsize=16)
def _kernel_fft(glare: GlarePSF, H: int, W: int) -> np.ndarray:
    out = np.fft.rfft2(_kernel(glare), (H, W))
    out.setflags(write=False)
    return out

"""Image sensor: electrons -> shot noise, read noise, gain, black level, saturation, 8-bit, JPEG."""

from __future__ import annotations

import dataclasses
import functools
import math

import cv2
import numpy as np


@dataclasses.dataclass(frozen=True)
class SensorModel:
    """Pixel electronics.

    gain_dn_per_e: digital numbers per electron. read_noise_e: Gaussian read noise (e- rms).
    full_well_e: electrons at which a pixel saturates. black_level_dn: offset added before
    quantisation. dark_current_e_per_s: thermal electrons per second. shot_noise / read_noise switch
    the two noise sources (``noise=False`` in :meth:`digitise` turns both off).
    jpeg_quality: None for raw frames, else the JPEG quality applied by :meth:`digitise`.
    gamma: output tone curve ``255 (x / 255)^(1 / gamma)`` applied to the linear level x before
    rounding (1 = linear raw-like output; about 2.2 for processed phone/camera JPEGs).
    tone_curve: "gamma" (the curve above) or "srgb" (IEC 61966-2-1: linear with slope 12.92 below
    0.31 % of full scale, then ``1.055 x^(1/2.4) - 0.055``; what phone JPEGs are encoded with).
    black_point_e: the image processor's black point: electrons (after read noise) below it become
    black, ``max(e - black_point_e, 0)``, as a phone's black clamp does to dark noise (0 = off).
    cfa: colour filter array of a colour sensor, its 2 x 2 tile row by row ("RGGB", "BGGR", "GRBG"
    or "GBRG"); None = monochrome. A colour sensor's frames are (H, W, 3) BGR: the raw mosaic (noise
    on every photosite, as on a monochrome one) is demosaiced (OpenCV bilinear), white-balanced,
    passed through the tone curve and rounded; colour JPEGs are written with 4:2:0 chroma.
    cfa_white: electrons of an R, G and B photosite per electron of a G photosite under the scene's
    white LEDs (the filters' and the silicon's response to their spectrum). wb_gains: the white
    balance applied after demosaicing (default 1 / cfa_white: white LEDs come out neutral).
    """

    gain_dn_per_e: float = 0.05
    read_noise_e: float = 3.0
    full_well_e: float = 6000.0
    black_level_dn: float = 2.0
    dark_current_e_per_s: float = 50.0
    shot_noise: bool = True
    jpeg_quality: int | None = None
    gamma: float = 1.0
    tone_curve: str = "gamma"
    black_point_e: float = 0.0
    cfa: str | None = None
    cfa_white: tuple = (0.55, 1.0, 0.7)
    wb_gains: tuple | None = None

    def __post_init__(self):
        if self.tone_curve not in ("gamma", "srgb"):
            raise ValueError(f"tone_curve must be 'gamma' or 'srgb', got {self.tone_curve!r}")
        if not self.black_point_e >= 0:
            raise ValueError("black_point_e must be >= 0")
        if self.cfa is not None and self.cfa not in CFA_CODES:
            raise ValueError(f"cfa must be one of {sorted(CFA_CODES)} or None, got {self.cfa!r}")
        if not self.gain_dn_per_e > 0:
            raise ValueError("gain_dn_per_e must be positive")
        if self.jpeg_quality is not None and not 1 <= int(self.jpeg_quality) <= 100:
            raise ValueError(f"jpeg_quality must be in 1..100, got {self.jpeg_quality}")

    def digitise(
        self,
        electrons: np.ndarray,
        exposure_s: float,
        rng: np.random.Generator | None,
        noise: bool = True,
        background_e: float | None = None,
    ):
        """Mean electrons (H, W) -> uint8 frame (H, W). rng may be None when noise is False.

        background_e: optional level shared by most pixels (the ambient); those pixels are drawn
        from the exact distribution of their DN (Poisson, read noise, gain, rounding, clipping
        summed analytically) by inverse-CDF lookup, which is faster than per-pixel Poisson.
        """
        e = np.asarray(electrons, dtype=np.float64)
        if self.cfa is not None:
            return self._digitise_mosaic(e, exposure_s, rng, noise)
        if not noise:
            return self._finish(np.rint(self._tone(self.expected_dn(e, exposure_s))).astype(np.uint8))
        if background_e is not None:
            # every pixel from the background law, then the others (LED light) drawn exactly
            img = _sample_codes(_table_cached(self, float(background_e), float(exposure_s)), e.size, rng)
            img = img.reshape(e.shape)
            idx = np.flatnonzero(e != background_e)
        else:
            img = np.empty(e.shape, np.uint8)
            idx = np.arange(e.size)
        er = e.ravel()[idx] + self.dark_current_e_per_s * exposure_s
        if self.shot_noise:
            er = rng.poisson(np.maximum(er, 0.0)).astype(np.float64)
        er = np.minimum(er, self.full_well_e)
        if self.read_noise_e > 0:
            er = er + rng.normal(0.0, self.read_noise_e, size=er.shape)
        if self.black_point_e > 0:
            er = np.maximum(er - self.black_point_e, 0.0)
        img.ravel()[idx] = np.rint(self._tone(er * self.gain_dn_per_e + self.black_level_dn)).astype(np.uint8)
        return self._finish(img)

    def _digitise_mosaic(self, e, exposure_s, rng, noise):
        """Raw mosaic electrons (H, W) -> BGR uint8 (H, W, 3): noise on every photosite, the black
        clamp and gain in 1/256 DN steps (16 bits, negative noise clipped), bilinear demosaicing,
        white balance, then the pedestal (``black_level_dn``, neutral), tone curve, rounding."""
        er = e + self.dark_current_e_per_s * exposure_s
        if noise:
            if self.shot_noise:
                er = rng.poisson(np.maximum(er, 0.0)).astype(np.float64)
            er = np.minimum(er, self.full_well_e)
            if self.read_noise_e > 0:
                er = er + rng.normal(0.0, self.read_noise_e, size=er.shape)
        else:
            er = np.minimum(er, self.full_well_e)
        if self.black_point_e > 0:
            er = np.maximum(er - self.black_point_e, 0.0)
        raw = np.clip(np.rint(256.0 * er * self.gain_dn_per_e), 0, 65535).astype(np.uint16)
        bgr = cv2.demosaicing(raw, CFA_CODES[self.cfa])
        lut = _mosaic_lut(self)  # white balance, pedestal, tone curve, rounding: one lookup per plane
        out = np.empty(bgr.shape, np.uint8)
        for c in range(3):
            out[..., c] = lut[c][bgr[..., c]]
        return self._finish(out)

    def cfa_index(self, height: int, width: int) -> np.ndarray:
        """(height, width) uint8 channel of each photosite (0 = R, 1 = G, 2 = B)."""
        return _cfa_index(self.cfa, int(height), int(width))

    def cfa_response(self, rgb=None) -> np.ndarray:
        """(3,) electrons of an R, G, B photosite per G electron of white, for a source of colour
        ``rgb`` relative to white (None = white)."""
        w = np.asarray(self.cfa_white, dtype=np.float64)
        return w if rgb is None else w * np.asarray(rgb, dtype=np.float64)

    def dn_distribution(self, electrons: float, exposure_s: float) -> np.ndarray:
        """Probabilities (256,) of each 8-bit output of a pixel with this mean electron count."""
        lam = float(electrons) + self.dark_current_e_per_s * exposure_s
        if self.shot_noise:
            lo, hi = max(0, int(lam - 12 * math.sqrt(lam) - 10)), int(lam + 12 * math.sqrt(lam) + 10)
            n = np.arange(lo, hi + 1, dtype=np.float64)
            logp = n * math.log(max(lam, 1e-300)) - lam - np.array([math.lgamma(k + 1) for k in n])
            pn = np.exp(logp)
            pn /= pn.sum()
        else:
            n, pn = np.array([lam]), np.array([1.0])
        n = np.minimum(n, self.full_well_e)
        # code d is produced when tone(e*g + b) lies in [d - 1/2, d + 1/2) (clipped ends absorb the tails)
        lin = self._tone_inverse(np.arange(257) - 0.5)  # linear level at each output code edge
        edges = (lin - self.black_level_dn) / self.gain_dn_per_e  # electrons
        if self.black_point_e > 0:  # e -> max(e - bp, 0): levels at or below the black go to black
            edges = np.where(lin > self.black_level_dn, edges + self.black_point_e, -np.inf)
        edges[0], edges[-1] = -np.inf, np.inf
        if self.read_noise_e > 0:
            z = (edges[None, :] - n[:, None]) / (self.read_noise_e * math.sqrt(2.0))
            cdf = 0.5 * (1.0 + _erf(z))
        else:
            cdf = (n[:, None] >= edges[None, :]).astype(np.float64)
        p = (pn[:, None] * np.diff(cdf, axis=1)).sum(0)
        return p / p.sum()

    def _tone(self, x):
        """Linear level (DN) -> output level in [0, 255] through the tone curve."""
        x = np.clip(x, 0.0, 255.0)
        if self.tone_curve == "srgb":
            y = x / 255.0
            return 255.0 * np.where(y <= 0.0031308, 12.92 * y, 1.055 * np.maximum(y, 0.0031308) ** (1 / 2.4) - 0.055)
        return x if self.gamma == 1.0 else 255.0 * (x / 255.0) ** (1.0 / self.gamma)

    def _tone_inverse(self, out):
        """Output level -> linear level (DN), the inverse of :meth:`_tone` on [0, 255] (clipped below at 0)."""
        y = np.clip(np.asarray(out, dtype=np.float64) / 255.0, 0.0, None)
        if self.tone_curve == "srgb":
            return 255.0 * np.where(y <= 0.04045, y / 12.92, ((y + 0.055) / 1.055) ** 2.4)
        return 255.0 * y**self.gamma

    def _finish(self, img):
        if self.jpeg_quality is not None:
            img = jpeg_roundtrip(img, int(self.jpeg_quality))
        return img

    def expected_dn(self, electrons: np.ndarray, exposure_s: float) -> np.ndarray:
        """Noise-free mean level in DN before quantisation (saturation applied), float."""
        e = np.asarray(electrons, dtype=np.float64) + self.dark_current_e_per_s * exposure_s
        return np.clip(np.minimum(e, self.full_well_e) * self.gain_dn_per_e + self.black_level_dn, 0, 255)


CFA_CODES = {  # 2 x 2 tile, row by row -> OpenCV's demosaicing code
    "RGGB": cv2.COLOR_BayerRGGB2BGR,
    "BGGR": cv2.COLOR_BayerBGGR2BGR,
    "GRBG": cv2.COLOR_BayerGRBG2BGR,
    "GBRG": cv2.COLOR_BayerGBRG2BGR,
}


@functools.lru_cache(maxsize=8)
def _mosaic_lut(sensor: SensorModel) -> np.ndarray:
    """(3, 65536) uint8: output code of each 16-bit demosaiced level (1/256 DN) in the B, G, R planes."""
    gains = sensor.wb_gains if sensor.wb_gains is not None else tuple(1.0 / c for c in sensor.cfa_white)
    level = np.arange(65536) / 256.0
    lut = np.stack([np.rint(sensor._tone(level * g + sensor.black_level_dn)) for g in gains[::-1]]).astype(np.uint8)
    lut.setflags(write=False)
    return lut


@functools.lru_cache(maxsize=8)
def _cfa_index(cfa: str, height: int, width: int) -> np.ndarray:
    tile = np.array([{"R": 0, "G": 1, "B": 2}[c] for c in cfa], np.uint8).reshape(2, 2)
    out = np.tile(tile, ((height + 1) // 2, (width + 1) // 2))[:height, :width]
    out.setflags(write=False)
    return out


def jpeg_roundtrip(img: np.ndarray, quality: int) -> np.ndarray:
    """Compress and decompress an 8-bit gray or BGR image with OpenCV's JPEG codec (colour: 4:2:0
    chroma, as phone cameras write)."""
    params = [cv2.IMWRITE_JPEG_QUALITY, int(quality)]
    if img.ndim == 3:
        params += [cv2.IMWRITE_JPEG_SAMPLING_FACTOR, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_420]
    ok, buf = cv2.imencode(".jpg", img, params)
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE if img.ndim == 2 else cv2.IMREAD_COLOR)


_CELLS = 1 << 16


@functools.lru_cache(maxsize=64)
def _table_cached(sensor: SensorModel, electrons: float, exposure_s: float):
    """Inverse-CDF lookup of the output code law: (cdf (255,), code at each cell start and end)."""
    cdf = np.cumsum(sensor.dn_distribution(electrons, exposure_s))[:-1]
    edges = np.arange(_CELLS + 1) / _CELLS
    lo = np.searchsorted(cdf, edges[:-1], side="right").astype(np.uint8)
    hi = np.searchsorted(cdf, np.nextafter(edges[1:], 0.0), side="right").astype(np.uint8)
    return cdf, lo, hi


def _sample_codes(table, n: int, rng: np.random.Generator) -> np.ndarray:
    """n exact draws from the code law: one lookup per draw, a search only where a cell of the
    lookup straddles a CDF step (a fraction <= 256 / 65536 of them)."""
    cdf, lo, hi = table
    u = rng.random(n)
    cell = (u * _CELLS).astype(np.int64)
    out = lo[cell]
    amb = np.flatnonzero(lo[cell] != hi[cell])
    if amb.size:
        out[amb] = np.searchsorted(cdf, u[amb], side="right").astype(np.uint8)
    return out


def _erf(x):
    """Vectorised erf (float64 accurate to ~1e-15 via math.erf)."""
    x = np.asarray(x, dtype=np.float64)
    out = np.empty_like(x)
    finite = np.isfinite(x)
    out[~finite] = np.sign(x[~finite])
    out[finite] = np.frompyfunc(math.erf, 1, 1)(x[finite]).astype(np.float64)
    return out

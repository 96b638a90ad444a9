"""A small rolling-shutter renderer for decoder tests, independent of ``occjax.sim``.

Pixel convention: pixel (i, j) has its centre at x = j, y = i (OpenCV). Row ``y`` (or column, for
``readout="cols"``) integrates light over ``[t0 + y * row_time_s, + exposure_s]``; each LED state is
a square wave whose frequency follows its symbol stream (symbol k holds over
``[tau + k / symbol_rate, tau + (k + 1) / symbol_rate)``). The exposure integral is taken by
numerical quadrature (not the closed form the decoder could share), discs are anti-aliased by
4x4 supersampling, then lens blur, motion blur, shot/read noise, quantisation and JPEG follow.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np


@dataclasses.dataclass
class Led:
    """One disc. ``freq_hz`` for a constant tone; ``symbols`` + ``freqs`` for 2FSOOK; neither: steady."""

    center: tuple[float, float]
    radius: float
    brightness: float = 0.8  # fraction of full scale when on
    freq_hz: float | None = None
    symbols: np.ndarray | None = None
    freqs: tuple[float, float] = (2000.0, 4000.0)
    symbol_rate_hz: float = 20.0
    tau_s: float = 0.0  # symbol clock offset
    phase: float = 0.0  # subcarrier phase in cycles
    axes_ratio: float = 1.0  # minor/major axis (ellipse), major along x rotated by angle
    angle_rad: float = 0.0

    def state(self, t: np.ndarray) -> np.ndarray:
        """On/off (float) at times t (s)."""
        if self.freq_hz is None and self.symbols is None:
            return np.ones_like(t)
        if self.symbols is not None:
            k = np.floor((t - self.tau_s) * self.symbol_rate_hz).astype(np.int64)
            sym = np.asarray(self.symbols)[np.clip(k, 0, len(self.symbols) - 1)]
            f = np.where(sym == 1, self.freqs[1], self.freqs[0])
        else:
            f = np.full_like(t, self.freq_hz)
        return (np.mod(t * f + self.phase, 1.0) < 0.5).astype(np.float64)


def row_on_fraction(led: Led, n_lines: int, t0: float, row_time_s: float, exposure_s: float, n_quad: int = 48):
    """Fraction of the exposure each readout line sees the LED on: shape (n_lines,)."""
    t = t0 + np.arange(n_lines)[:, None] * row_time_s + (np.arange(n_quad)[None, :] + 0.5) / n_quad * exposure_s
    return led.state(t).mean(axis=1)


def disc_coverage(shape, led: Led, ss: int = 4) -> np.ndarray:
    """Anti-aliased coverage of the (elliptic) disc, by ss x ss supersampling: (H, W) float."""
    h, w = shape
    cx, cy = led.center
    r = led.radius
    x0, x1 = max(0, int(cx - r - 2)), min(w, int(cx + r + 3))
    y0, y1 = max(0, int(cy - r - 2)), min(h, int(cy + r + 3))
    out = np.zeros(shape)
    if x1 <= x0 or y1 <= y0:
        return out
    off = (np.arange(ss) + 0.5) / ss - 0.5
    ys = (np.arange(y0, y1)[:, None] + off[None, :]).ravel()
    xs = (np.arange(x0, x1)[:, None] + off[None, :]).ravel()
    X, Y = np.meshgrid(xs - cx, ys - cy)
    c, s = np.cos(led.angle_rad), np.sin(led.angle_rad)
    u, v = c * X + s * Y, -s * X + c * Y
    inside = (u / r) ** 2 + (v / (r * led.axes_ratio)) ** 2 <= 1.0
    cov = inside.reshape(y1 - y0, ss, x1 - x0, ss).mean(axis=(1, 3))
    out[y0:y1, x0:x1] = cov
    return out


def glare_kernel(share: float, scale_px: float, extent_px: float) -> np.ndarray:
    """Normalised long-tailed PSF (2 n + 1, 2 n + 1), n = extent_px (share is unused here)."""
    n = int(extent_px)
    yy, xx = np.mgrid[-n : n + 1, -n : n + 1]
    k = (1 + (xx * xx + yy * yy) / scale_px**2) ** -1.5
    k[xx * xx + yy * yy > n * n] = 0
    return k / k.sum()


def render(
    shape=(600, 800),
    leds=(),
    *,
    t0: float = 0.0,
    row_time_s: float = 1 / 24000,
    exposure_s: float = 1 / 8000,
    readout: str = "rows",
    background: float = 0.03,
    blobs=(),  # (cx, cy, sigma_px, peak): smooth ambient blobs, unmodulated
    blur_sigma: float = 1.0,
    motion_px: float = 0.0,
    motion_angle_rad: float = 0.0,
    occluders=(),  # (x0, y0, x1, y1) rectangles painted at background level (before blur)
    full_well: float = 2000.0,  # photo-electrons at full scale: shot noise
    read_noise: float = 0.004,  # fraction of full scale
    bits: int = 8,
    colour: bool = False,
    jpeg_quality: int | None = None,
    gamma: float | None = None,  # sensor tone curve: value ** (1 / gamma) before quantisation
    seed: int = 0,
    glare: tuple[float, float, float] | None = None,  # (share of the light, core scale px, extent px)
) -> np.ndarray:
    """Render one frame; returns uint8/uint16 (H, W) or (H, W, 3) BGR.

    glare: veiling glare, a share of each LED's light spread by the long-tailed (Moffat, beta =
    1.5) PSF ``(1 + (rho / scale)^2)^-1.5`` truncated at ``extent``, before the line's modulation is
    applied (glare and scatter happen in the optics, within the line's exposure)."""
    rng = np.random.default_rng(seed)
    h, w = shape
    # render in sensor orientation (readout along rows); transpose at the end for "cols"
    sh = (h, w) if readout == "rows" else (w, h)
    img = np.full(sh, background, dtype=np.float64)
    yy, xx = np.mgrid[0 : sh[0], 0 : sh[1]]
    for bx, by, bs, bp in blobs:
        if readout == "cols":
            bx, by = by, bx
        img += bp * np.exp(-((xx - bx) ** 2 + (yy - by) ** 2) / (2 * bs**2))
    kern = glare_kernel(*glare) if glare else None
    for led in leds:
        if readout == "cols":
            led = dataclasses.replace(led, center=(led.center[1], led.center[0]), angle_rad=np.pi / 2 - led.angle_rad)
        cov = disc_coverage(sh, led)
        if kern is not None:  # veiling glare: a share of the disc's light spread by a long-tailed PSF
            cov = (1 - glare[0]) * cov + glare[0] * cv2.filter2D(cov, -1, kern, borderType=cv2.BORDER_CONSTANT)
        frac = row_on_fraction(led, sh[0], t0, row_time_s, exposure_s)
        img += led.brightness * cov * frac[:, None]
    for x0, y0, x1, y1 in occluders:
        if readout == "cols":
            x0, y0, x1, y1 = y0, x0, y1, x1
        img[int(y0) : int(y1), int(x0) : int(x1)] = background
    if blur_sigma > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_sigma)
    if motion_px > 0:
        n = int(np.ceil(motion_px)) * 2 + 1
        k = np.zeros((n, n))
        c = n // 2
        for s in np.linspace(-motion_px / 2, motion_px / 2, 8 * n):
            k[int(round(c + s * np.sin(motion_angle_rad))), int(round(c + s * np.cos(motion_angle_rad)))] += 1
        img = cv2.filter2D(img, -1, k / k.sum())
    img = np.clip(img, 0, None)
    img = rng.poisson(img * full_well) / full_well + rng.normal(0, read_noise, img.shape)
    if gamma:
        img = np.clip(img, 0, 1) ** (1.0 / gamma)
    if readout == "cols":
        img = img.T
    if colour:
        img = np.stack([img * 0.9, img, img * 0.95], axis=-1)
    top = (1 << bits) - 1
    out = np.clip(np.round(img * top), 0, top).astype(np.uint8 if bits == 8 else np.uint16)
    if jpeg_quality is not None:
        ok, buf = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
        assert ok
        out = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    return out


PAPER = dict(row_time_s=1 / 24000, exposure_s=1 / 8000, f0=2000.0, f1=4000.0, fps=20.0)


def paper_meta(leds_ids_positions, *, framing="paper", row_time_s=PAPER["row_time_s"], width=800, height=600, **extra):
    """meta.json content for a 2FSOOK recording with the paper's parameters."""
    meta = {
        "camera": {"width": width, "height": height, "row_time_s": row_time_s, "exposure_s": PAPER["exposure_s"]},
        "fps": PAPER["fps"],
        "modulation": {"scheme": "2fsook", "f0_hz": PAPER["f0"], "f1_hz": PAPER["f1"], "framing": framing},
        "leds": [{"id": int(i), "position_m": list(map(float, p))} for i, p in leds_ids_positions],
    }
    meta.update(extra)
    return meta


def fsook_leds(ids, centers, radii, *, code, n_frames, fps=20.0, clock_offset=0.0, seed=0, **kw):
    """2FSOOK LEDs sending their packets with random symbol-clock phase and a clock offset."""
    from occjax.protocol import encode_stream

    rng = np.random.default_rng(seed)
    out = []
    for led_id, c, r in zip(ids, centers, radii, strict=True):
        rate = code.symbol_rate_hz * (1 + clock_offset)
        n_sym = int(n_frames / fps * rate) + 4
        tau = -rng.uniform(0, 1 / rate)
        syms = encode_stream(led_id, n_sym, code, phase=int(rng.integers(code.packet_length)))
        out.append(
            Led(
                c,
                r,
                symbols=syms,
                freqs=(code.f0_hz, code.f1_hz),
                symbol_rate_hz=rate,
                tau_s=tau,
                phase=rng.uniform(),
                **kw,
            )
        )
    return out


def make_recording(
    path,
    ids,
    centers,
    radii,
    *,
    framing="paper",
    n_frames=40,
    clock_offset=0.0,
    seed=0,
    steady=(),
    frame_format="png",
    jpeg_quality=95,
    render_kw=None,
    meta_extra=None,
):
    """Write a 2FSOOK recording with the paper's camera; returns (path, leds)."""
    from occjax.io import write_recording
    from occjax.protocol import LineCode

    code = LineCode(framing=framing)
    leds = fsook_leds(ids, centers, radii, code=code, n_frames=n_frames, clock_offset=clock_offset, seed=seed)
    leds += [Led(c, r) for c, r in steady]
    rk = dict(row_time_s=PAPER["row_time_s"], exposure_s=PAPER["exposure_s"])
    rk.update(render_kw or {})
    shape = rk.pop("shape", (600, 800))
    frames = (render(shape, leds, t0=n / PAPER["fps"], seed=seed * 1000 + n, **rk) for n in range(n_frames))
    meta = paper_meta(
        [(i, (0.5 * k, 0.0, 2.0)) for k, i in enumerate(ids)], framing=framing, width=shape[1], height=shape[0]
    )
    meta["camera"]["row_time_s"] = rk["row_time_s"]
    if meta_extra:
        meta.update(meta_extra)
    write_recording(path, meta, frames, frame_format=frame_format, jpeg_quality=jpeg_quality)
    return path, leds

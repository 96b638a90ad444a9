"""Robustness sweep of the single-frame decoder on frames it was not designed on.

Frames come from the independent renderer ``occjax/testing/stripes.py`` (not ``occjax.sim``), extended here
only by wrapping it (the renderer file is not changed):

* ``lens_effects``: temporarily replaces ``_stripes.disc_coverage`` so that each LED disc is
  multiplied by a radial emission profile (``dome``: 1 - 0.5 rho^2, rim at 50 %; ``gauss``: rim at
  25 %; ``hotspot``: an off-centre bright spot) and by lens vignetting ``1 - v (d / d_corner)^2``,
  and so that ``Window`` objects (steady bright rectangles, e.g. a sunlit window) render;
* a post-processing path (``tone``, ``tint``, ``sharpen``): the renderer gives a linear 16-bit
  frame (noise, sensor clipping at full scale included), then per-channel tint (coloured LED light,
  so 4:2:0 chroma subsampling of the JPEG matters), tone curve (gamma and an S-curve), unsharp
  masking (phone sharpening), 8-bit quantisation and JPEG are applied here.

Sensor saturation needs no wrapper: ``Led.brightness > 1`` is clipped at full scale by the
renderer's quantisation, after the optical blur (flat-topped bands, a wider halo).

Baseline ("phone"): 1920x1080 landscape, readout along rows, 20 ms frame read-out (t_r = 18.5 us,
f0 period 27 lines), exposure 1/8000 s, 4 OCC LEDs ~80 px across + 1 steady light, colour JPEG 90,
gamma 2.2, lens blur sigma 1 px, shot + read noise, 30 fps with one symbol per frame and a random
symbol clock phase per LED. Each case changes one factor; the last group combines several.

Per case, over N renders (random LED positions, sub-pixel centres, symbols, band phases, clock
phases, noise): detection rate (a reported LED within 3 px of a true modulated LED), symbol error
rate (decided symbols that are wrong, over LEDs without a symbol boundary inside), erasure rate
(symbol None), boundary LEDs (flagged with the right before/after, or decided, against the symbol
at the LED's centre line), centre error median / 95th percentile, false LEDs (a reported LED that
matches no true modulated LED, classified by what is there).

One render again (every failure example in the JSON names its seed, = (case index + 1) * 1000 + i):
``img, truth, kw, _ = scene(dict(BASE, **overrides), seed)``, then
``decode_frame(img, kw.pop("row_time_s"), **kw)``.

Usage: OMP_NUM_THREADS=1 python scripts/decode_robustness.py [--renders 20] [--only SUBSTR] [--no-figure]
Writes benchmarks/results/decode_robustness.json and docs/figures/decode_robustness.png.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse  # noqa: E402
import contextlib  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from collections import Counter  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from occjax.decode import decode_frame  # noqa: E402
from occjax.testing import stripes as _stripes  # noqa: E402
from occjax.testing.stripes import Led  # noqa: E402

cv2.setNumThreads(1)

F0, F1 = 2000.0, 4000.0
MATCH_PX = 3.0


# ----------------------------------------------------------------------------- renderer wrappers


@dataclasses.dataclass
class Window(Led):
    """A steady bright rectangle (window, screen, lamp shade): half sizes along the Led's axes."""

    half_w: float = 100.0
    half_h: float = 60.0


def _profile(kind, X, Y, r, led):
    """Radial emission profile of the disc (X, Y: pixel offsets from the centre)."""
    rho2 = (X * X + Y * Y) / (r * r)
    if kind == "dome":
        return 1.0 - 0.5 * rho2
    if kind == "gauss":
        return np.exp(-rho2 / (2 * 0.6**2))
    if kind == "hotspot":  # chip off-centre behind the diffuser: 0.4 at the far rim, 1 at the spot
        ang = 2 * math.pi * ((led.phase * 7.31) % 1.0)  # a fixed pseudo-random direction per LED
        ox, oy = 0.3 * r * math.cos(ang), 0.3 * r * math.sin(ang)
        return 0.4 + 0.6 * np.exp(-((X - ox) ** 2 + (Y - oy) ** 2) / (2 * (0.6 * r) ** 2))
    raise ValueError(kind)


@contextlib.contextmanager
def lens_effects(profile: str | None = None, vignette: float = 0.0, windows: bool = True):
    """Within the block, ``_stripes.render`` draws LED discs with an emission profile, applies
    vignetting to every emitter and knows :class:`Window` rectangles."""
    orig = _stripes.disc_coverage
    if not profile and not vignette and not windows:
        yield  # nothing to change: the renderer as it is
        return

    def coverage(shape, led, ss=4):
        h, w = shape
        cx, cy = led.center
        if isinstance(led, Window):
            ext = math.hypot(led.half_w, led.half_h) + 2
            x0, x1 = max(0, int(cx - ext)), min(w, int(cx + ext) + 1)
            y0, y1 = max(0, int(cy - ext)), min(h, int(cy + ext) + 1)
            cov = np.zeros(shape)
            off = (np.arange(ss) + 0.5) / ss - 0.5
            ys = (np.arange(y0, y1)[:, None] + off[None, :]).ravel()
            xs = (np.arange(x0, x1)[:, None] + off[None, :]).ravel()
            X, Y = np.meshgrid(xs - cx, ys - cy)
            c, s = math.cos(led.angle_rad), math.sin(led.angle_rad)
            u, v = c * X + s * Y, -s * X + c * Y
            inside = (np.abs(u) <= led.half_w) & (np.abs(v) <= led.half_h)
            cov[y0:y1, x0:x1] = inside.reshape(y1 - y0, ss, x1 - x0, ss).mean(axis=(1, 3))
        else:
            cov = orig(shape, led, ss)
            r = led.radius
            x0, x1 = max(0, int(cx - r - 2)), min(w, int(cx + r + 3))  # the box disc_coverage fills
            y0, y1 = max(0, int(cy - r - 2)), min(h, int(cy + r + 3))
        if x1 <= x0 or y1 <= y0:
            return cov
        Yg, Xg = np.mgrid[y0:y1, x0:x1].astype(np.float64)
        g = np.ones((y1 - y0, x1 - x0))
        if profile and not isinstance(led, Window):
            g = g * _profile(profile, Xg - cx, Yg - cy, led.radius, led)
        if vignette:
            d2 = ((Xg - (w - 1) / 2) ** 2 + (Yg - (h - 1) / 2) ** 2) / (((w - 1) / 2) ** 2 + ((h - 1) / 2) ** 2)
            g = g * (1.0 - vignette * d2)
        cov[y0:y1, x0:x1] *= g
        return cov

    _stripes.disc_coverage = coverage
    try:
        yield
    finally:
        _stripes.disc_coverage = orig


def s_curve(y, a=3.0):
    """Contrast S-curve on [0, 1] (phone 'look'), fixed points 0, 0.5, 1."""
    return 0.5 * (np.tanh(a * (y - 0.5)) / math.tanh(a / 2) + 1.0)


def render_frame(shape, leds, *, tone=None, tint=None, sharpen=0.0, gamma=None, colour=False, jpeg=None, **kw):
    """``_stripes.render`` plus (optionally) tint / tone curve / sharpening after the sensor."""
    if tone is None and tint is None and not sharpen:
        return _stripes.render(shape, leds, gamma=gamma, colour=colour, jpeg_quality=jpeg, **kw)
    lin = _stripes.render(shape, leds, bits=16, gamma=None, colour=False, jpeg_quality=None, **kw)
    y = lin.astype(np.float64) / 65535.0
    if colour:
        y = y[..., None] * np.asarray(tint if tint is not None else (0.9, 1.0, 0.95))[None, None, :]  # BGR
    if gamma:
        y = y ** (1.0 / gamma)
    if tone == "scurve":
        y = s_curve(y)
    if sharpen:
        y = y + sharpen * (y - cv2.GaussianBlur(y, (0, 0), 1.5))
    out = np.clip(np.round(y * 255), 0, 255).astype(np.uint8)
    if jpeg is not None:
        ok, buf = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg)])  # 4:2:0 for colour
        assert ok
        out = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    return out


# ----------------------------------------------------------------------------- cases

BASE = dict(
    shape=(1080, 1920),  # (H, W) of the image
    readout="rows",
    readout_ms=20.0,  # frame read-out time: t_r = readout_ms / lines
    n_leds=4,
    diam=80.0,
    diam_jitter=0.1,
    brightness=0.8,
    n_steady=1,
    n_windows=0,
    blobs=0,
    blob_peak=0.5,  # ambient blob peak (fraction of full scale)
    min_gap=None,  # px between discs; None: 2 x the widest dark band + 20 px (no merging)
    exposure=1 / 8000,
    gamma=2.2,
    colour=True,
    jpeg=90,
    tone=None,
    tint=None,
    sharpen=0.0,
    blur=1.0,
    motion=0.0,
    motion_angle=0.0,
    full_well=2000.0,
    read_noise=0.004,
    background=0.01,
    profile=None,
    vignette=0.0,
    fps=30.0,
    clock=1.0,  # symbol rate / fps
    edge_gap=None,  # (lo, hi): modulated LEDs lo..hi px from a border across the readout axis
    boundary=False,  # force a symbol change inside every LED (middle 70 % of its lines)
    renders=None,  # None: the --renders default
)


def _cases():
    c = []

    def add(group, name, **kw):
        c.append((group, name, kw))

    add("baseline", "phone 1920x1080 rows 20ms")
    # --- resolution, orientation, readout time (LED size ~7.5 % of the short side)
    add("resolution", "640x480 rows 33ms", shape=(480, 640), readout_ms=33, diam=36)
    add("resolution", "640x480 rows 20ms", shape=(480, 640), diam=36)
    add("resolution", "640x480 rows 10ms", shape=(480, 640), readout_ms=10, diam=36)
    add("resolution", "1280x720 rows 20ms", shape=(720, 1280), diam=54)
    add("resolution", "1920x1080 rows 10ms", readout_ms=10)
    add("resolution", "1920x1080 rows 33ms", readout_ms=33)
    add("resolution", "1920x1080 cols 20ms", readout="cols")
    add("resolution", "1080x1920 portrait cols 20ms", shape=(1920, 1080), readout="cols")
    add("resolution", "1080x1920 portrait rows 20ms", shape=(1920, 1080))
    add("resolution", "4032x3024 rows 33ms", shape=(3024, 4032), readout_ms=33, diam=227, renders=6)
    add("resolution", "4032x3024 rows 10ms", shape=(3024, 4032), readout_ms=10, diam=227, renders=6)
    add("resolution", "3024x4032 portrait cols 20ms", shape=(4032, 3024), readout="cols", diam=227, renders=6)
    # --- LED size (baseline camera: f0 period 27 lines)
    for d in (20, 26, 30, 40, 60, 120, 200):
        add("LED size", f"LED {d} px", diam=d, diam_jitter=0.03, n_leds=6 if d < 100 else 4)
    add("LED size", "LED 400 px", diam=400, diam_jitter=0.03, n_leds=2, n_steady=0)
    # --- scene content
    add("scene", "8 LEDs + 3 steady + window + blob", n_leds=8, n_steady=3, n_windows=1, blobs=1)
    add("scene", "saturated window + blobs", n_windows=2, blobs=2, n_steady=2)
    add("scene", "6 LEDs + 3 dim ambient blobs (peak 0.1)", n_leds=6, blobs=3, blob_peak=0.1)
    add("scene", "dense LEDs (gap >= 8 px)", n_leds=12, n_steady=3, min_gap=8.0, diam=70)
    add("scene", "LEDs 2-20 px from top/bottom border", edge_gap=(2.0, 20.0), n_leds=4)
    add(
        "scene",
        "LEDs 2-20 px from left/right border",
        edge_gap=(2.0, 20.0),
        n_leds=4,
        readout="cols",
        shape=(1920, 1080),
    )
    # --- exposure
    for name, e in (("1/16000", 1 / 16000), ("1/5000", 1 / 5000), ("1/4000", 1 / 4000), ("1/3000", 1 / 3000)):
        add("exposure", f"exposure {name}", exposure=e)
    add("exposure", "exposure 1/2000", exposure=1 / 2000)
    add("exposure", "exposure 1/1000", exposure=1 / 1000)
    # --- tone, saturation, brightness, noise
    add("tone", "linear (no gamma)", gamma=None)
    add("tone", "gamma 2.8", gamma=2.8)
    add("tone", "gamma 2.2 + S-curve", tone="scurve")
    add("tone", "S-curve + sharpening", tone="scurve", sharpen=1.0)
    for b in (1.5, 3.0, 8.0):
        add("saturation", f"brightness {b:g}x full scale", brightness=b)
    add("saturation", "brightness 3x, blur 2.5", brightness=3.0, blur=2.5)
    for b in (0.3, 0.2, 0.1):
        add("low light", f"brightness {b:g}", brightness=b)
    add("low light", "brightness 0.1, high ISO", brightness=0.1, full_well=300.0, read_noise=0.012)
    # --- compression, colour
    add("JPEG/colour", "PNG (no JPEG)", jpeg=None)
    for q in (50, 70, 95):
        add("JPEG/colour", f"JPEG {q}", jpeg=q)
    add("JPEG/colour", "gray JPEG 70", colour=False, jpeg=70)
    add("JPEG/colour", "blue LED light JPEG 70 (4:2:0)", tint=(1.0, 0.45, 0.15), jpeg=70)
    add("JPEG/colour", "warm LED light JPEG 50 (4:2:0)", tint=(0.35, 0.7, 1.0), jpeg=50)
    # --- blur
    add("blur", "defocus sigma 0.5", blur=0.5)
    add("blur", "defocus sigma 2", blur=2.0)
    add("blur", "defocus sigma 3", blur=3.0)
    add("blur", "motion 3 px along lines", motion=3.0, motion_angle=0.0)
    add("blur", "motion 4 px at 45 deg", motion=4.0, motion_angle=math.pi / 4)
    add("blur", "motion 6 px across lines", motion=6.0, motion_angle=math.pi / 2)
    # --- symbol timing
    add("symbols", "clock +1.5 % (random phase)", clock=1.015)
    add("symbols", "boundary inside every LED", boundary=True)
    add("symbols", "boundary inside, LED 40 px", boundary=True, diam=40, n_leds=6)
    add("symbols", "boundary inside, LED 200 px", boundary=True, diam=200)
    # --- emission profile, vignetting
    add("profile", "dome disc (rim 50 %)", profile="dome")
    add("profile", "gaussian disc (rim 25 %)", profile="gauss")
    add("profile", "gaussian disc, linear sensor (no gamma)", profile="gauss", gamma=None)
    add("profile", "off-centre hot spot", profile="hotspot")
    add("profile", "vignetting 0.5", vignette=0.5, n_leds=6)
    add("profile", "vignetting 0.7 + gaussian disc", vignette=0.7, profile="gauss", n_leds=6)
    # --- combined worst realistic cases
    add(
        "combined",
        "12MP phone: 33ms, JPEG 70, dome, vignette, sat 1.5x, blur 2, motion 2",
        shape=(3024, 4032),
        readout_ms=33,
        diam=160,
        jpeg=70,
        profile="dome",
        vignette=0.5,
        brightness=1.5,
        blur=2.0,
        motion=2.0,
        motion_angle=0.7,
        exposure=1 / 5000,
        tone="scurve",
        sharpen=0.6,
        renders=6,
    )
    add(
        "combined",
        "webcam 640x480 33ms: JPEG 50, 1/5000, dim noisy, blur 1.5",
        shape=(480, 640),
        readout_ms=33,
        diam=30,
        n_leds=4,
        jpeg=50,
        exposure=1 / 5000,
        brightness=0.25,
        full_well=400.0,
        read_noise=0.01,
        blur=1.5,
    )
    add(
        "combined",
        "portrait cols 30ms: warm JPEG 80, sat 3x, gauss disc, window",
        shape=(1920, 1080),
        readout="cols",
        readout_ms=30,
        diam=60,
        n_leds=6,
        n_steady=2,
        n_windows=1,
        tint=(0.35, 0.7, 1.0),
        jpeg=80,
        brightness=3.0,
        profile="gauss",
        blur=1.5,
        vignette=0.4,
    )
    add(
        "combined",
        "far LEDs 32 px: JPEG 70, blur 1.5, motion 2, clock +1 %",
        diam=32,
        n_leds=6,
        jpeg=70,
        blur=1.5,
        motion=2.0,
        motion_angle=1.2,
        clock=1.01,
    )
    return c


# ----------------------------------------------------------------------------- one render


def _place(rng, shape, radii, min_gap, margin=12.0, tries=4000, edge=None):
    """Random non-overlapping centres (x, y); fewer if they do not fit. ``edge`` = (lo, hi, axis):
    the first discs sit lo..hi px from the top or bottom (axis 1) / left or right (axis 0) border."""
    h, w = shape
    out = []
    for k, r in enumerate(radii):
        for _ in range(tries):
            x = rng.uniform(r + margin, w - 1 - r - margin)
            y = rng.uniform(r + margin, h - 1 - r - margin)
            if edge is not None and edge[3] <= k < edge[4]:
                g = rng.uniform(edge[0], edge[1])
                size = h if edge[2] == 1 else w
                v = r + g if rng.uniform() < 0.5 else size - 1 - r - g
                x, y = (x, v) if edge[2] == 1 else (v, y)
            if all(math.hypot(x - ox, y - oy) > r + orr + min_gap for ox, oy, orr in out):
                out.append((x, y, r))
                break
    return out


def scene(p: dict, seed: int):
    """Render one frame of case parameters p: (image, truth dict, decode kwargs)."""
    rng = np.random.default_rng(seed)
    h, w = p["shape"]
    lines = h if p["readout"] == "rows" else w
    tr = p["readout_ms"] * 1e-3 / lines
    te = p["exposure"]
    rate = p["fps"] * p["clock"]
    t0 = rng.integers(0, 1000) / p["fps"]
    n_mod, n_st, n_win = p["n_leds"], p["n_steady"], p["n_windows"]
    radii = [0.5 * p["diam"] * (1 + p["diam_jitter"] * rng.uniform(-1, 1)) for _ in range(n_mod)]
    radii += [0.5 * p["diam"] * rng.uniform(0.8, 1.3) for _ in range(n_st)]
    win = []
    for _ in range(n_win):  # windows first (largest), then the discs around them
        hw, hh = rng.uniform(0.12, 0.2) * min(h, w), rng.uniform(0.08, 0.14) * min(h, w)
        win.append((hw, hh))
    # LEDs off the border by more than the decoder's closing reach (see the "near border" case)
    margin = 8.0 + max(12.0, 1.0 / (2 * F0 * tr))
    edge = None
    if p["edge_gap"] is not None:
        edge = (*p["edge_gap"], 1 if p["readout"] == "rows" else 0, n_win, n_win + n_mod)
    gap = p["min_gap"] if p["min_gap"] is not None else 20.0 + 2.0 / (2 * F0 * tr)
    placed = _place(rng, (h, w), [math.hypot(a, b) for a, b in win] + radii, gap, margin, edge=edge)
    wins, discs = placed[:n_win], placed[n_win:]
    leds, truth = [], []
    n_sym = int((t0 + 0.2) * rate) + 8
    for k, (x, y, r) in enumerate(discs):
        if k >= n_mod:
            leds.append(Led((x, y), r, brightness=p["brightness"]))
            continue
        syms = rng.integers(0, 2, n_sym)
        line_c = y if p["readout"] == "rows" else x
        if p["boundary"]:
            # a symbol change at the centre time of a line in the middle 70 % of the LED
            lb = line_c + rng.uniform(-0.7, 0.7) * r
            tb = t0 + lb * tr + 0.5 * te
            kb = int(math.floor(tb * rate)) + 1  # the change is the start of symbol kb
            tau = tb - kb / rate
            syms[kb] = 1 - syms[kb - 1]
        else:
            tau = -rng.uniform(0, 1 / rate)
        led = Led(
            (x, y),
            r,
            brightness=p["brightness"],
            symbols=syms,
            freqs=(F0, F1),
            symbol_rate_hz=rate,
            tau_s=tau,
            phase=rng.uniform(),
        )
        leds.append(led)
        # truth: the symbols the LED's lines see (line l exposes [t0 + l tr, + te])
        ka = int(math.floor((t0 + (line_c - r) * tr - tau) * rate))
        kz = int(math.floor((t0 + (line_c + r) * tr + te - tau) * rate))
        seen = syms[ka : kz + 1]
        centre_sym = int(syms[int(math.floor((t0 + line_c * tr + 0.5 * te - tau) * rate))])
        change = [j for j in range(ka + 1, kz + 1) if syms[j] != syms[j - 1]]
        bnd = None
        if change:
            j = change[0]
            line_b = ((j / rate + tau) - t0 - 0.5 * te) / tr
            bnd = dict(line=line_b, before=int(syms[j - 1]), after=int(syms[j]))
        truth.append(
            dict(
                center=(x, y),
                radius=r,
                symbol=int(seen[0]) if not change else None,
                centre_symbol=centre_sym,
                boundary=bnd,
            )
        )
    windows = []
    for (x, y, _), (hw, hh) in zip(wins, win, strict=True):
        ang = rng.uniform(-0.3, 0.3)
        windows.append(Window((x, y), 1.0, brightness=rng.uniform(1.2, 2.5), half_w=hw, half_h=hh, angle_rad=ang))
    blobs = []
    for _ in range(p["blobs"]):
        bxy = (rng.uniform(0.1, 0.9) * w, rng.uniform(0.1, 0.9) * h)
        blobs.append((*bxy, rng.uniform(0.05, 0.12) * min(h, w), p["blob_peak"]))
    kw = dict(
        row_time_s=tr,
        exposure_s=te,
        readout=p["readout"],
        background=p["background"],
        blobs=blobs,
        blur_sigma=p["blur"],
        motion_px=p["motion"],
        motion_angle_rad=p["motion_angle"],
        full_well=p["full_well"],
        read_noise=p["read_noise"],
        seed=int(rng.integers(1 << 31)),
        t0=t0,
    )
    with lens_effects(p["profile"], p["vignette"], windows=bool(windows)):
        img = render_frame(
            (h, w),
            windows + leds,
            tone=p["tone"],
            tint=p["tint"],
            sharpen=p["sharpen"],
            gamma=p["gamma"],
            colour=p["colour"] or p["tint"] is not None,
            jpeg=p["jpeg"],
            **kw,
        )
    others = dict(
        steady=[(x, y, r) for x, y, r in discs[n_mod:]],
        windows=[(x, y, hw, hh) for (x, y, _), (hw, hh) in zip(wins, win, strict=True)],
        blobs=[(bx, by, bs) for bx, by, bs, _ in blobs],
    )
    dec_kw = dict(row_time_s=tr, freqs_hz=(F0, F1), readout_axis=p["readout"], min_led_px=20)
    return img, dict(leds=truth, **others), dec_kw, kw


# ----------------------------------------------------------------------------- scoring


def _classify_false(o, truth):
    x, y = o["center_px"]
    for t in truth["leds"]:
        if math.hypot(x - t["center"][0], y - t["center"][1]) < t["radius"]:
            return "near a true LED (mislocated / split)"
    for sx, sy, sr in truth["steady"]:
        if math.hypot(x - sx, y - sy) < sr + 5:
            return "steady light"
    for wx, wy, hw, hh in truth["windows"]:
        if abs(x - wx) < hw + 20 and abs(y - wy) < hh + 20:
            return "window"
    for bx, by, bs in truth["blobs"]:
        if math.hypot(x - bx, y - by) < 3 * bs:
            return "ambient blob"
    return "nothing there"


def _reason_at(xy, rejected):
    x, y = xy
    for r in rejected:
        x0, y0, x1, y1 = r["box_px"]
        if x0 <= x <= x1 and y0 <= y <= y1:
            return r["reason"].split(" (")[0]
    return "no region"


def score(leds_out, rejected, truth):
    """Per-render records: one per true modulated LED, and the false LEDs."""
    recs = []
    used = set()
    pairs = []
    for i, t in enumerate(truth["leds"]):
        for j, o in enumerate(leds_out):
            d = math.hypot(o["center_px"][0] - t["center"][0], o["center_px"][1] - t["center"][1])
            pairs.append((d, i, j))
    pairs.sort()
    match = {}
    for d, i, j in pairs:
        if d < MATCH_PX and i not in match and j not in used:
            match[i] = (j, d)
            used.add(j)
    for i, t in enumerate(truth["leds"]):
        rec = dict(truth=t)
        if i not in match:
            rec.update(detected=False, miss_reason=_reason_at(t["center"], rejected))
            recs.append(rec)
            continue
        j, d = match[i]
        o = leds_out[j]
        rec.update(detected=True, err=d, out=o)
        s = o.get("symbol")
        if t["boundary"] is None:
            if o.get("boundary"):
                rec["kind"] = "false boundary"
            elif s is None:
                rec["kind"] = "erased"
            else:
                rec["kind"] = "ok" if s == t["symbol"] else "wrong"
        else:
            b = t["boundary"]
            if o.get("boundary"):
                sp = o["split"]
                good = sp["before"] == b["before"] and sp["after"] == b["after"]
                rec["kind"] = "boundary ok" if good else "boundary wrong"
                rec["split_err"] = sp["line"] - b["line"]
            elif s is None:
                rec["kind"] = "boundary erased"
            else:
                rec["kind"] = "boundary decided ok" if s == t["centre_symbol"] else "boundary decided wrong"
        recs.append(rec)
    false = []
    for j, o in enumerate(leds_out):
        if j not in used:
            false.append(dict(out=o, what=_classify_false(o, truth)))
    return recs, false


def ideal_depth(p, f, tr):
    """Band depth an ideal decoder could see (no noise, no JPEG): the renderer's line on-fraction
    for a steady tone f, blurred along the readout axis (lens Gaussian, motion component along it),
    then for points spread over the disc (emission profile) and the colour channels (tint, luma
    weights): brightness x gain, clipped at full scale, tone curve; averaged like the decoder's line
    mean; returned: the amplitude of its fundamental over the curve's maximum (the disc level)."""
    n = 4096
    led = Led((0.0, 0.0), 1.0, freq_hz=f, phase=0.123)
    y = _stripes.row_on_fraction(led, n, 0.0, tr, p["exposure"], n_quad=96)
    if p["blur"] > 0:
        y = cv2.GaussianBlur(y.reshape(-1, 1), (1, 0), p["blur"], borderType=cv2.BORDER_REFLECT).ravel()
    m = p["motion"] * abs(math.sin(p["motion_angle"]) if p["readout"] == "rows" else math.cos(p["motion_angle"]))
    if m >= 1:
        k = int(round(m)) | 1
        y = np.convolve(y, np.ones(k) / k, mode="same")
    y = y[200:-200]
    gains = np.ones(1)
    if p["profile"]:
        q = np.random.default_rng(0).uniform(-1, 1, (400, 2))
        q = q[(q**2).sum(1) <= 1]
        gains = _profile(p["profile"], q[:, 0], q[:, 1], 1.0, led)
    chan = [(1.0, 1.0)]
    if p["tint"] is not None:
        chan = list(zip((0.114, 0.587, 0.299), p["tint"], strict=True))  # BGR luma weights, gains
    tot = np.zeros_like(y)
    for wc, gc in chan:
        v = np.clip(p["brightness"] * gc * gains[:, None] * y[None, :], 0.0, 1.0)
        if p["gamma"]:
            v = v ** (1.0 / p["gamma"])
        if p["tone"] == "scurve":
            v = s_curve(v)
        tot += wc * v.mean(axis=0)
    ph = 2 * np.pi * f * tr * np.arange(tot.size)
    a = 2 * np.hypot((tot * np.cos(ph)).mean(), (tot * np.sin(ph)).mean())
    return float(a / max(tot.max(), 1e-9))


def physics_notes(p):
    """What the physics of the case predicts (independent of the decoder)."""
    h, w = p["shape"]
    lines = h if p["readout"] == "rows" else w
    tr = p["readout_ms"] * 1e-3 / lines
    notes = []
    per0 = p["diam"] * F0 * tr
    if per0 < 0.9:
        notes.append(f"LED holds {per0:.2f} f0 periods (< 0.9: erased by design)")
    elif per0 < 1.15:
        notes.append(f"LED holds {per0:.2f} f0 periods (near the 0.9-period limit; profile = diameter - 1 lines)")
    depth = {}
    for name, f in (("f0", F0), ("f1", F1)):
        if f * tr > 0.5:
            notes.append(f"{name} above line Nyquist")
        depth[name] = ideal_depth(p, f, tr)
        if depth[name] < 0.05:  # the decoder's min_depth
            notes.append(f"{name} bands washed out (ideal depth {depth[name]:.3f})")
        elif depth[name] < 0.1:
            notes.append(f"{name} bands marginal (ideal depth {depth[name]:.3f})")
    return notes, per0, tr, depth


def summarise(name, group, p, recs, false, times):
    det = [r for r in recs if r["detected"]]
    pure = [r for r in det if r["truth"]["boundary"] is None]
    bnd_all = [r for r in recs if r["truth"]["boundary"] is not None]
    kinds = Counter(r["kind"] for r in det)
    decided = kinds["ok"] + kinds["wrong"]
    errs = np.array([r["err"] for r in det]) if det else np.zeros(0)
    notes, per0, tr, depth = physics_notes(p)
    n_true = len(recs)
    out = dict(
        group=group,
        name=name,
        params={k: v for k, v in p.items()},
        row_time_us=tr * 1e6,
        f0_periods_per_led=per0,
        physics=notes,
        ideal_depth=depth,
        renders=times["n"],
        true_leds=n_true,
        detected=len(det),
        detection_rate=len(det) / max(n_true, 1),
        pure_detected=len(pure),
        decided=decided,
        wrong=kinds["wrong"],
        ser=kinds["wrong"] / decided if decided else None,
        erased=kinds["erased"] + kinds["false boundary"],
        false_boundary=kinds["false boundary"],
        erasure_rate=(kinds["erased"] + kinds["false boundary"]) / len(pure) if pure else None,
        boundary_leds=len(bnd_all),
        boundary=dict(
            ok=kinds["boundary ok"],
            wrong_split=kinds["boundary wrong"],
            decided_ok=kinds["boundary decided ok"],
            decided_wrong=kinds["boundary decided wrong"],
            erased=kinds["boundary erased"],
            missed=sum(1 for r in bnd_all if not r["detected"]),
        ),
        centre_err_median_px=float(np.median(errs)) if errs.size else None,
        centre_err_p95_px=float(np.percentile(errs, 95)) if errs.size else None,
        centre_err_max_px=float(errs.max()) if errs.size else None,
        miss_reasons=dict(Counter(r["miss_reason"] for r in recs if not r["detected"])),
        false_leds=len(false),
        false_decided=sum(1 for f in false if f["out"].get("symbol") is not None),
        false_what=dict(Counter(f["what"] for f in false)),
        cpu_render_s=times["render"] / max(times["n"], 1),
        cpu_decode_ms=1e3 * times["decode"] / max(times["n"], 1),
    )
    # a few failure examples (render seed + LED) for reproducers
    ex = []
    for r in recs:
        k = r.get("kind")
        bad = (not r["detected"]) or k in ("wrong", "boundary wrong", "boundary decided wrong", "false boundary")
        bad = bad or (r["detected"] and r["err"] > 0.5)
        if bad and len(ex) < 6:
            e = dict(seed=r["seed"], truth_center=list(r["truth"]["center"]), truth_radius=r["truth"]["radius"])
            e.update(truth_symbol=r["truth"]["symbol"], truth_boundary=r["truth"]["boundary"])
            if r["detected"]:
                o = r["out"]
                e.update(kind=k, err_px=r["err"], center=o["center_px"], radius=o["radius_px"])
                e.update(freq_hz=o["freq_hz"], symbol=o.get("symbol"), confidence=o.get("confidence"))
                e.update(boundary=o.get("boundary"), split=o.get("split"))
            else:
                e.update(kind="missed", reason=r["miss_reason"])
            ex.append(e)
    for f in false[:3]:
        o = f["out"]
        ex.append(dict(seed=f["seed"], kind="false LED", what=f["what"], center=o["center_px"], freq_hz=o["freq_hz"]))
    out["examples"] = ex
    return out


def run_case(group, name, overrides, n_default, seed0):
    p = dict(BASE)
    p.update(overrides)
    n = p["renders"] or n_default
    recs, false = [], []
    times = dict(render=0.0, decode=0.0, n=n)
    for i in range(n):
        seed = seed0 * 1000 + i
        c0 = time.process_time()
        img, truth, dkw, _ = scene(p, seed)
        c1 = time.process_time()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            leds, rej = decode_frame(img, dkw.pop("row_time_s"), return_rejected=True, **dkw)
        c2 = time.process_time()
        times["render"] += c1 - c0
        times["decode"] += c2 - c1
        r, f = score(leds, rej, truth)
        for x in r + f:
            x["seed"] = seed
        recs += r
        false += f
    return summarise(name, group, p, recs, false, times)


# ----------------------------------------------------------------------------- output


def _fmt(v, f="{:.3f}"):
    return "-" if v is None else f.format(v)


def flags(s):
    """Failure flags of a case (see the brief): wrong symbols, detection < 95 %, erasures > 10 %,
    false LEDs, centre p95 > 0.5 px; marked 'physics' where the case's physics predicts it."""
    fl = []
    if s["wrong"] or s["boundary"]["wrong_split"] or s["boundary"]["decided_wrong"]:
        fl.append("WRONG")
    if s["detection_rate"] < 0.95:
        fl.append("DET")
    if s["erasure_rate"] is not None and s["erasure_rate"] > 0.10:
        fl.append("ERAS")
    if s["false_leds"]:
        fl.append("FALSE")
    if s["centre_err_p95_px"] is not None and s["centre_err_p95_px"] > 0.5:
        fl.append("CENTRE")
    return fl


def table(results):
    hdr = (
        "| group | case | t_r (us) | f0 per. | LEDs | det % | wrong / decided | eras % | boundary LEDs: ok/dec ok/"
        "wrong/eras/miss | centre med / p95 (px) | false | flags | misses |"
    )
    lines = [hdr, "|" + "---|" * 13]
    for s in results:
        b = s["boundary"]
        bnd = f"{s['boundary_leds']}: {b['ok']}/{b['decided_ok']}/{b['wrong_split'] + b['decided_wrong']}/{b['erased']}/{b['missed']}"
        fl = flags(s)
        if fl and s["physics"]:
            fl.append("(physics: " + "; ".join(s["physics"]) + ")")
        fw = ", ".join(f"{k} {v}" for k, v in s["false_what"].items())
        miss = ", ".join(f"{k} {v}" for k, v in s["miss_reasons"].items())
        eras = "-" if s["erasure_rate"] is None else f"{100 * s['erasure_rate']:.1f}"
        if s["false_boundary"]:
            eras += f" ({s['false_boundary']} false bnd)"
        lines.append(
            f"| {s['group']} | {s['name']} | {s['row_time_us']:.2f} | {s['f0_periods_per_led']:.2f} | {s['true_leds']} | "
            f"{100 * s['detection_rate']:.1f} | {s['wrong']} / {s['decided']} | {eras} | {bnd} | "
            f"{_fmt(s['centre_err_median_px'])} / {_fmt(s['centre_err_p95_px'])} | {s['false_leds']}"
            f"{' (' + fw + ')' if fw else ''} | {' '.join(fl)} | {miss} |"
        )
    return "\n".join(lines)


def figure(results, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [s["name"] if len(s["name"]) <= 46 else s["name"][:44] + "..." for s in results]
    y = np.arange(len(names))
    fig, axes = plt.subplots(1, 4, figsize=(15, 0.22 * len(names) + 1.5), sharey=True)
    det = [100 * s["detection_rate"] for s in results]
    eras = [100 * (s["erasure_rate"] or 0) for s in results]

    def wrong_frac(s):  # wrong decided symbols over decided ones, boundary LEDs included
        b = s["boundary"]
        bad = s["wrong"] + b["decided_wrong"] + b["wrong_split"]
        n = s["decided"] + b["decided_ok"] + b["decided_wrong"] + b["ok"] + b["wrong_split"]
        return 100 * bad / n if n else 0.0

    ser = [wrong_frac(s) for s in results]
    p95 = [s["centre_err_p95_px"] or 0 for s in results]
    fal = [s["false_leds"] / max(s["renders"], 1) for s in results]
    axes[0].barh(y, det, color="tab:green")
    axes[0].axvline(95, color="k", lw=0.6, ls="--")
    axes[0].set_xlabel("detection (%)")
    axes[1].barh(y - 0.2, eras, height=0.4, color="tab:orange", label="erasures (no boundary)")
    axes[1].barh(y + 0.2, ser, height=0.4, color="tab:red", label="wrong decided symbols (incl. boundary LEDs)")
    axes[1].axvline(10, color="k", lw=0.6, ls="--")
    axes[1].set_xlabel("erasures / wrong symbols (%)")
    axes[1].legend(fontsize=7, loc="lower right")
    axes[2].barh(y, p95, color="tab:blue")
    axes[2].axvline(0.5, color="k", lw=0.6, ls="--")
    axes[2].set_xscale("log")
    axes[2].set_xlabel("centre error p95 (px)")
    axes[3].barh(y, fal, color="tab:purple")
    axes[3].set_xlabel("false LEDs per frame")
    axes[0].set_yticks(y)
    axes[0].set_yticklabels(names, fontsize=6)
    axes[0].set_ylim(len(names) - 0.5, -0.5)
    for ax in axes:
        ax.tick_params(labelsize=7)
        ax.grid(axis="x", alpha=0.3)
    fig.suptitle(
        "decode_frame on occjax/testing/stripes.py renders: one factor at a time around a 1080p phone, then combined",
        fontsize=10,
    )
    fig.subplots_adjust(
        left=0.25, right=0.99, top=1 - 0.6 / fig.get_figheight(), bottom=0.6 / fig.get_figheight(), wspace=0.08
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def decoder_version():
    """Which decoder ran: the package path, a hash of occjax/decode/*.py and, where ROOT is a git
    checkout, its HEAD and whether occjax/decode differs from it."""
    import hashlib
    import subprocess

    import occjax.decode as dec

    src = Path(dec.__file__).parent
    h = hashlib.sha1()
    for f in sorted(src.glob("*.py")):
        h.update(f.name.encode() + f.read_bytes())
    out = dict(path=str(src), sources_sha1=h.hexdigest())
    try:
        git = ["git", "-C", str(src.parent.parent)]
        out["git_head"] = subprocess.run(
            git + ["rev-parse", "HEAD"], capture_output=True, text=True, check=True
        ).stdout.strip()
        st = subprocess.run(
            git + ["status", "--porcelain", "occjax/decode"], capture_output=True, text=True, check=True
        )
        out["decode_dirty"] = bool(st.stdout.strip())
    except (OSError, subprocess.CalledProcessError):
        out["git_head"] = os.environ.get("DECODER_COMMIT", "unknown")
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--renders", type=int, default=20, help="renders per case (big frames: their own count)")
    ap.add_argument("--only", default=None, help="run only cases whose name contains this")
    ap.add_argument("--no-figure", action="store_true")
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/decode_robustness.json"))
    ap.add_argument("--figure", default=str(ROOT / "docs/figures/decode_robustness.png"))
    ap.add_argument("--figure-only", action="store_true", help="redraw the figure and table from --out")
    a = ap.parse_args(argv)
    if a.figure_only:
        doc = json.loads(Path(a.out).read_text())
        print(table(doc["cases"]))
        figure(doc["cases"], Path(a.figure))
        return
    version = decoder_version()
    print("decoder:", version, flush=True)
    results = []
    t_start = time.process_time()
    w_start = time.time()
    for k, (group, name, ov) in enumerate(_cases()):
        if a.only and a.only.lower() not in name.lower() and a.only.lower() != group.lower():
            continue
        c0 = time.process_time()
        s = run_case(group, name, ov, a.renders, seed0=k + 1)
        results.append(s)
        print(
            f"[{time.process_time() - c0:6.1f} s] {group:11s} {name:60s} det {100 * s['detection_rate']:5.1f}% "
            f"wrong {s['wrong']}/{s['decided']} eras {_fmt(s['erasure_rate'], '{:.2f}')} "
            f"p95 {_fmt(s['centre_err_p95_px'])} false {s['false_leds']} {' '.join(flags(s))}",
            flush=True,
        )
    print()
    print(table(results))
    doc = dict(
        description=__doc__.split("\n\n")[0],
        decoder=version,
        baseline=BASE,
        match_px=MATCH_PX,
        cpu_s=time.process_time() - t_start,
        wall_s=time.time() - w_start,
        cases=results,
    )
    if not a.only:
        Path(a.out).parent.mkdir(parents=True, exist_ok=True)
        Path(a.out).write_text(json.dumps(doc, indent=1, default=float))
        if not a.no_figure:
            figure(results, Path(a.figure))
    print(f"\ntotal CPU {doc['cpu_s']:.0f} s, wall {doc['wall_s']:.0f} s")


if __name__ == "__main__":
    main()

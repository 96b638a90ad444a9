"""One frame: regions -> outline/centre -> band profile -> frequency, symbol, boundary.

Per-region work is a handful of vectorised NumPy/OpenCV calls on the region's crop; the spectral
stage (the heavy one) runs batched over all regions of the frame.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np

from occjax.modulation import SCHEMES
from occjax.modulation.binary import BinaryScheme

from . import frequency, halo, heap, symbols, tone
from .measure import VERT_SHRINK, Measurements, kernel_rows, measure_crops, stack_columns_step
from .regions import detect_regions, frame_buffers, prepare, region_masks


@dataclasses.dataclass(frozen=True)
class FrameParams:
    """What the decoder needs to know about the camera and the transmitters.

    freqs_hz: (f0, f1) for a binary-symbol scheme (``"2fsook"``, ``"nrz"``: regions carry a
    symbol); the tone set for ``scheme="tone"``. scheme: a name in :data:`occjax.modulation.SCHEMES`.
    """

    row_time_s: float
    freqs_hz: tuple[float, ...] = (2000.0, 4000.0)
    scheme: str = "2fsook"
    readout_axis: str = "rows"
    exposure_s: float | None = None
    min_led_px: float = 20.0
    min_depth: float = 0.05  # band amplitude / disc level below which a region is "unmodulated"
    min_f: float = 25.0  # F statistic of the band fit below which a region is "unmodulated"
    tolerance: float = 0.15  # relative distance of the measured frequency to a subcarrier
    min_confidence: float = 0.9
    detect_boundaries: bool = True
    whole_extent: bool = True  # measure over the LED's halo too (occjax.decode.halo)
    drift: float = 0.01  # tones: the oscillators' relative drift (range of each tone hypothesis)

    def __post_init__(self):
        if not (self.row_time_s and self.row_time_s > 0 and math.isfinite(self.row_time_s)):
            raise ValueError(f"row_time_s must be a positive number, got {self.row_time_s!r}")
        if not self.freqs_hz or min(self.freqs_hz) <= 0:
            raise ValueError(f"freqs_hz must be positive frequencies, got {self.freqs_hz!r}")
        if self.scheme not in SCHEMES:
            raise ValueError(f"scheme must be one of {tuple(SCHEMES)}, got {self.scheme!r}")
        if self.binary and len(self.freqs_hz) != 2:
            raise ValueError(f"{self.scheme} needs (f0, f1), got {self.freqs_hz!r}")

    @property
    def binary(self) -> bool:
        """Regions carry one binary symbol on two subcarriers (a symbol decision per region)."""
        return issubclass(SCHEMES[self.scheme], BinaryScheme)

    @property
    def dark_band_rows(self) -> float:
        """Widest dark band (rows): half a period of the lowest frequency, + exposure smear."""
        return 1.0 / (2.0 * min(self.freqs_hz) * self.row_time_s)


def _nu_range(p: FrameParams):
    """Search band: from 0.3 x the lowest expected frequency (a row time 3x too long still shows)
    up to the Nyquist limit of the rows (0.5 cycle/row)."""
    return 0.3 * min(f * p.row_time_s for f in p.freqs_hz), 0.5


@functools.lru_cache(maxsize=64)
def _hypotheses(p: FrameParams):
    """The hypotheses' frequencies (cycles/row) evaluated with the spectrum: the two symbols'
    (binary schemes) or every tone's over its drift (:func:`occjax.decode.tone.hypothesis_grid`)."""
    nus = [f * p.row_time_s for f in p.freqs_hz]
    g = symbols.hypothesis_grid(nus) if p.binary else tone.hypothesis_grid(nus, p.drift)
    g.flags.writeable = False
    return g


def measure_regions(gray: np.ndarray, dark_band_rows: float, min_led_px: float, scale: float = 1.0):
    """Detection + outline + band profile of every candidate (oriented frame, ``gray * scale`` in [0, 1]).

    Returns items [(rows, profile, weight)], records [dict] (same order), rejected [dict].
    """
    (T, Y, W, lens), recs, rejected = measure_regions_batch(gray, dark_band_rows, min_led_px, scale)
    items = [(T[k, :n], Y[k, :n], W[k, :n]) for k, n in enumerate(lens.tolist())]
    return items, recs, rejected


def _size_groups(size, max_ratio: float = 2.0) -> list:
    """Indices of regions in groups of similar size (ascending; a group's largest is at most
    ``max_ratio`` x its smallest)."""
    order = np.argsort(size, kind="stable")
    groups, start = [], 0
    for j in range(1, len(order) + 1):
        if j == len(order) or size[order[j]] > max_ratio * size[order[start]]:
            groups.append(order[start:j])
            start = j
    return groups


def _measure_frames(frames, kh, max_ratio: float = 2.0) -> list:
    """:func:`occjax.decode.measure.measure_crops` of all regions of several frames, in stacks of
    similar box size: one stack is padded to its largest box, so a window or an ambient blob
    would otherwise make every LED's measurement as costly as its own (robustness sweep, 8 LEDs +
    window + blob at 1920x1080: 37 -> 22 ms per frame).

    frames: [(gray, scale, Regions)] (oriented native frames, one dtype and scale). Returns one
    :class:`Measurements` per frame. Each region's numbers are those of its frame measured alone:
    what depends on the stack's width in that frame's own stacks (regions grouped by size), the
    profiles' column step, the covariance's bounds and whether that stack holds an ellipse, is
    passed per region (``widths``, ``heights``, ``groups``); a frame's stack is never split, and
    only stacks of one column step are stacked together."""
    crops, masks, y0, bg, size, step, width, height, group = [], [], [], [], [], [], [], [], []
    n_groups = 0
    for gray, _, regs in frames:
        boxes = regs.boxes
        if not len(boxes):
            continue
        sz = np.maximum(boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1]).astype(np.float64)
        wd, ht, gr = (np.empty(len(boxes), np.int64) for _ in range(3))
        for g in _size_groups(sz, max_ratio):  # (the widest and tallest crop of the frame's own stack)
            wd[g], ht[g] = int((boxes[g, 2] - boxes[g, 0]).max()), int((boxes[g, 3] - boxes[g, 1]).max())
            gr[g] = n_groups
            n_groups += 1
        masks += region_masks(regs, range(len(boxes)))
        crops += [gray[y:y1, x0:x1] for x0, y, x1, y1 in boxes.tolist()]
        y0.append(boxes[:, 1])
        bg += [regs.background] * len(boxes)
        size.append(sz)
        width.append(wd)
        height.append(ht)
        group.append(gr)
        step.append([stack_columns_step(w) for w in wd.tolist()])
    n = [len(regs.boxes) for _, _, regs in frames]
    if not crops:
        return [measure_crops([], [], [], [], 1.0, np.uint8, kh) for _ in frames]
    y0, size, step, width, height, group = (np.concatenate(a) for a in (y0, size, step, width, height, group))
    dtype, scale = frames[0][0].dtype, frames[0][1]
    # stacks of whole frame stacks (units): of one column step, each unit's smallest region at
    # most max_ratio x the stack's first unit's (so a stack's regions are within max_ratio^2)
    units = [np.flatnonzero(group == u) for u in range(n_groups)]
    units.sort(key=lambda u: (step[u[0]], size[u].min()))
    stacks, cur = [], []
    for u in units:
        if cur and (step[u[0]] != step[cur[0][0]] or size[u].min() > max_ratio * size[cur[0]].min()):
            stacks.append(np.concatenate(cur))
            cur = []
        cur.append(u)
    stacks.append(np.concatenate(cur))
    parts = []
    for sel in stacks:
        m = measure_crops(
            [crops[i] for i in sel], [masks[i] for i in sel], y0[sel], [bg[i] for i in sel], scale, dtype, kh,
            widths=width[sel], heights=height[sel], groups=group[sel],
        )  # fmt: skip
        parts.append((sel, m))
    # back to each frame's regions in order: the stacks' rows in one array per field (padded to
    # the longest profile), then one gather per frame
    L = max(m.rows.shape[1] for _, m in parts)
    order = np.concatenate([sel for sel, _ in parts])
    back = np.empty_like(order)
    back[order] = np.arange(len(order))

    def cat(name):
        return np.concatenate([np.pad(getattr(m, name), ((0, 0), (0, L - m.rows.shape[1]))) for _, m in parts])[back]

    rows, prof, wt = cat("rows"), cat("profile"), cat("weight")
    n_rows = np.concatenate([m.n_rows for _, m in parts])[back]
    cov = np.concatenate([m.center_cov for _, m in parts])[back]
    blur = np.concatenate([m.edge_sigma for _, m in parts])[back]
    outlines = [o for _, m in parts for o in m.outlines]
    amp = [a for _, m in parts for a in m.amp]
    out, first = [], 0
    for nf in n:
        if nf == 0:
            out.append(measure_crops([], [], [], [], scale, dtype, kh))
            continue
        i = back[first : first + nf]
        s = slice(first, first + nf)
        first += nf
        out.append(
            Measurements(
                [outlines[k] for k in i.tolist()], [amp[k] for k in i.tolist()], rows[s], prof[s], wt[s], n_rows[s],
                cov[s], blur[s],
            )
        )  # fmt: skip
    return out


def _records(shape, regs, meas: Measurements, min_led_px: float):
    """One frame's measured regions -> ((T, Y, W) (K, L) zero-padded profiles of the accepted
    ones, lens (K,)), their records, the rejected ones (with a reason)."""
    h, w = shape
    rejected = []
    boxes = regs.boxes.tolist()
    # regions whose detection touches the border are measured too: an LED a few pixels from the
    # border (its blur reaches it) is whole; the fitted outline decides (lines that reach the
    # border give no edge points, and an outline leaving the image is rejected)
    keep, recs = [], []
    for k, (out, n, touches) in enumerate(zip(meas.outlines, meas.n_rows.tolist(), regs.cut.tolist(), strict=True)):
        rec = {"box": tuple(boxes[k])}
        reason = None
        if out is None:
            reason = "no measurable outline"
        else:
            cx, cy, r = out.cx + boxes[k][0], out.cy + boxes[k][1], out.radius
            if cx - out.a < 0.5 or cy - out.a < 0.5 or cx + out.a > w - 1.5 or cy + out.a > h - 1.5:
                reason = "cut by the image border"
            elif 2 * r < 0.5 * min_led_px:
                reason = f"too small ({2 * r:.1f} px across)"
            elif n < 6:
                reason = "too few rows"
            elif n < 0.5 * 2 * math.hypot(out.a * math.sin(out.angle_rad), out.b * math.cos(out.angle_rad)):
                # a disc's light spans its outline's lines; a lit strip (a wall light seen along
                # the lines) fits a large circle through its ends but lights only a few lines
                reason = f"not a disc (the outline spans {2 * out.b:.0f}+ lines, light on {n})"
        if reason is not None:
            # a region that touches the border and fails is the part of an LED inside the image
            rejected.append({**rec, "reason": "cut by the image border" if touches else reason})
            continue
        keep.append(k)
        recs.append({**rec, "cx": cx, "cy": cy, "outline": out, "level": meas.amp[k], "background": regs.background})
        recs[-1]["center_cov"] = meas.center_cov[k]
        recs[-1]["edge_sigma"] = float(meas.edge_sigma[k])
    lens = meas.n_rows[keep]
    L = max(int(lens.max()) if len(keep) else 0, 1)
    return (meas.rows[keep, :L], meas.profile[keep, :L], meas.weight[keep, :L], lens), recs, rejected


def measure_frames(frames, dark_band_rows: float, min_led_px: float) -> list:
    """:func:`measure_regions_batch` of several oriented frames [(gray, scale)]: one list entry
    per frame, the regions of all frames measured in shared stacks (grouped by dtype and scale)."""
    kh = kernel_rows(dark_band_rows)
    regs = [detect_regions(g, dark_band_rows, min_led_px=min_led_px, scale=sc) for g, sc in frames]
    out = [None] * len(frames)
    keys: dict = {}
    for f, (g, sc) in enumerate(frames):
        keys.setdefault((g.dtype.str, float(sc)), []).append(f)
    for fs in keys.values():
        meas = _measure_frames([(frames[f][0], frames[f][1], regs[f]) for f in fs], kh)
        for f, m in zip(fs, meas, strict=True):
            out[f] = _records(frames[f][0].shape, regs[f], m, min_led_px)
    return out


def measure_regions_batch(gray: np.ndarray, dark_band_rows: float, min_led_px: float, scale: float = 1.0):
    """:func:`measure_regions` with the profiles as one batch: ((T, Y, W) (K, L) zero-padded as
    :func:`frequency.pad_batch` makes them, lens (K,)), records, rejected."""
    return measure_frames([(gray, scale)], dark_band_rows, min_led_px)[0]


def _trend_rms(y, w) -> float:
    """Weighted RMS of y about its weighted least-squares line (rows as abscissa index)."""
    x = np.arange(len(y), dtype=np.float64)
    sw = w.sum()
    if sw <= 0 or len(y) < 3:
        return 0.0
    mx, my = (w * x).sum() / sw, (w * y).sum() / sw
    dx, dy = x - mx, y - my
    sxx = (w * dx * dx).sum()
    slope = (w * dx * dy).sum() / sxx if sxx > 0 else 0.0
    r = dy - slope * dx
    return float(np.sqrt((w * r * r).sum() / sw))


def _trend_rms_batch(Y, W, n) -> np.ndarray:
    """:func:`_trend_rms` of K zero-padded profiles at once. Y, W: (K, L); n: (K,) lengths."""
    x = np.arange(Y.shape[1], dtype=np.float64)[None, :]
    sw = W.sum(1, keepdims=True)
    ok = (sw[:, 0] > 0) & (n >= 3)
    sw = np.where(sw > 0, sw, 1.0)
    mx, my = (W * x).sum(1, keepdims=True) / sw, (W * Y).sum(1, keepdims=True) / sw
    dx, dy = x - mx, Y - my
    sxx = (W * dx * dx).sum(1, keepdims=True)
    slope = np.where(sxx > 0, (W * dx * dy).sum(1, keepdims=True) / np.where(sxx > 0, sxx, 1.0), 0.0)
    r = dy - slope * dx
    return np.where(ok, np.sqrt((W * r * r).sum(1, keepdims=True) / sw)[:, 0], 0.0)


def _smooth_envelope(T, Y, W, n_rows, nu_pk, rss_pk, p: FrameParams) -> np.ndarray:
    """(K,) bool: the region's best band frequency is far from every expected one, the region spans
    at least 1.5 periods of the lowest expected frequency, and a quartic in the line explains its
    profile at least as well as that sinusoid does (both models have five parameters: 1, u, u^2,
    u^3, u^4 against 1, u, cos, sin and the frequency).

    That is a steady lamp whose disc is not uniform (a diffuser's hot spot, a dome, vignetting):
    its line profile is one smooth bump, which the spectrum reads as a low "frequency". Bands
    hold a sinusoid at the subcarrier, which no low-order polynomial follows over a period: a
    region near an expected frequency is never tested, nor one shorter than 1.5 periods of the
    lowest (there a partial band and a bump cannot be told apart; it stays an LED, erased).
    """
    nus = np.asarray(p.freqs_hz) * p.row_time_s
    span = T[np.arange(len(T)), np.maximum(n_rows - 1, 0)] - T[:, 0] + 1.0
    off = np.min(np.abs(nu_pk[:, None] / nus[None, :] - 1.0), axis=1) > p.tolerance
    off &= span * nus.min() >= 1.5
    out = np.zeros(len(nu_pk), bool)
    if not off.any():
        return out
    i = np.flatnonzero(off)
    t, y, w = T[i], Y[i], W[i]
    u = frequency._centre_rows(t, w)  # in [-1, 1]
    B = np.stack([np.ones_like(u), u, u * u, u**3, u**4], axis=-1)  # (k, L, 5)
    Bw = B * w[..., None]
    G = np.matmul(Bw.transpose(0, 2, 1), B) + 1e-12 * np.eye(5)
    r = np.matmul(Bw.transpose(0, 2, 1), y[..., None])
    beta = np.linalg.solve(G, r)
    rss_poly = np.maximum((w * y * y).sum(1) - (r[..., 0] * beta[..., 0]).sum(1), 0.0)
    out[i] = rss_poly <= rss_pk[i]
    return out


def _halo_profiles(gray, scale, recs, idx, others, nus):
    """Whole-extent profiles (:mod:`occjax.decode.halo`) of the regions ``idx`` whose light
    reaches beyond the disc: {k: (rows, profile, weight, halo info)}. The LEDs' own discs
    decide which pixels each owns; ``others``: boxes of the frame's other bright regions."""

    def disc(r):  # an outline larger than the region it was fitted to is not a disc
        bx = r["box"]
        return 2 * r["outline"].radius <= 1.5 * max(bx[2] - bx[0], bx[3] - bx[1])

    others = list(others) + [recs[k]["box"] for k in idx if not disc(recs[k])]
    idx = [k for k in idx if disc(recs[k])]
    centres = [(recs[k]["cx"], recs[k]["cy"]) for k in idx]
    radii = [math.sqrt(recs[k]["outline"].a * recs[k]["outline"].b) for k in idx]
    amps = [recs[k]["level"] for k in idx]
    out = {}
    if not idx:
        return out
    lit = halo.annulus_lit(gray, scale, centres, radii, recs[idx[0]]["background"])
    for j, k in enumerate(idx):
        rec = recs[k]
        if not lit[j] or amps[j] <= 0:
            continue
        bx = rec["box"]
        boxes = [b for b in others if not (b[0] < bx[2] and bx[0] < b[2] and b[1] < bx[3] and bx[1] < b[3])]
        hp = halo.halo_profile(
            gray, scale, j, centres, radii, amps, rec["background"], rec["core"], nus[k], boxes=boxes, lit=True
        )
        if hp is not None:
            out[k] = hp
    return out


@dataclasses.dataclass
class _Spectral:
    """The spectral stage of K profiles (all (K,) unless noted)."""

    nu: np.ndarray
    rss: np.ndarray
    rss0: np.ndarray
    amp: np.ndarray
    n_rows: np.ndarray
    fstat: np.ndarray
    sigma_nu: np.ndarray
    smooth: np.ndarray
    modulated: np.ndarray
    first: np.ndarray  # first and last measured line
    last: np.ndarray
    dec: symbols.SymbolDecisions | None
    tone_ll: np.ndarray  # tones: (K, I, len(tone.DETUNE)) band log-likelihoods (tone.band_loglik); else (K, 0, 0)
    tone_ll_peak: np.ndarray  # (K,) the same at the band peak
    tone_sigma: np.ndarray  # (K,) the peak's tempered sigma (cycles/row)


def _spectral(T, Y, W, radii, p: FrameParams) -> _Spectral:
    """Frequency, band statistics and (2FSOOK) symbol decisions of K padded profiles."""
    lo, hi = _nu_range(p)
    grid = frequency.frequency_grid(lo, hi, T.shape[1], oversample=1.25)
    res = frequency.peak_frequency(T, Y, W, grid, extra=_hypotheses(p), refine_passes=1 if p.binary else 2)
    nu_pk, rss_pk, rss0, amp_pk, n_rows = res[:5]
    dof = np.maximum(n_rows - 4, 1)
    fstat = ((rss0 - rss_pk) / 2) / np.maximum(rss_pk / dof, 1e-15)
    sigma_nu = frequency.frequency_sigma(T, W, rss_pk, amp_pk, n_rows)
    modulated = (amp_pk >= p.min_depth) & (fstat >= p.min_f)
    smooth = _smooth_envelope(T, Y, W, n_rows, nu_pk, rss_pk, p) & modulated
    modulated &= ~smooth
    dec = None
    tone_ll, tone_ll_peak, tone_sigma = np.zeros((len(T), 0, 0)), np.zeros(len(T)), np.zeros(len(T))
    if not p.binary:
        # tempering: the residual's correlation at the peak and at the best tone hypothesis
        rss_h = res[5]
        nu_h = _hypotheses(p)[np.argmin(rss_h, axis=1)]
        TT, YY, WW = (np.concatenate([a, a]) for a in (T, Y, W))  # (one batched call for both)
        rho = frequency.residual_lag1(TT, YY, WW, np.concatenate([nu_pk, nu_h])).reshape(2, -1).max(axis=0)
        tone_ll, tone_ll_peak, tone_sigma = tone.band_loglik(rss_h, rss_pk, n_rows, rho, sigma_nu)
    if p.binary:
        nu0, nu1 = (f * p.row_time_s for f in p.freqs_hz)
        dec = symbols.decide(
            T,
            Y,
            W,
            nu0,
            nu1,
            nu_pk,
            rss_pk,
            tolerance=p.tolerance,
            min_confidence=p.min_confidence,
            detect_boundaries=p.detect_boundaries,
            rss_grid=res[5],
            rss0=rss0,
            cap_rows=[max(0.0, min(1.0 + 0.1 * r, 0.3 * r) - VERT_SHRINK) + 1.0 for r in radii],
        )
        modulated |= dec.boundary  # two subcarriers in one region: no single sinusoid fits, the split model does
    kk = np.arange(len(T))
    last = T[kk, np.maximum(n_rows - 1, 0)]
    return _Spectral(
        nu_pk,
        rss_pk,
        rss0,
        amp_pk,
        n_rows,
        fstat,
        sigma_nu,
        smooth,
        modulated,
        T[:, 0],
        last,
        dec,
        tone_ll,
        tone_ll_peak,
        tone_sigma,
    )


@functools.cache
def _names(cls) -> tuple:
    """A dataclass' field names (``dataclasses.fields`` costs tens of microseconds a call)."""
    return tuple(f.name for f in dataclasses.fields(cls))


def _replace(a: _Spectral, idx, b: _Spectral) -> _Spectral:
    """``a`` with the regions ``idx`` taken from ``b`` (same order)."""
    out = {}
    for name in _names(_Spectral):
        x, y = getattr(a, name), getattr(b, name)
        if name == "dec":
            out[name] = (
                None
                if x is None
                else symbols.SymbolDecisions(
                    *(_put(getattr(x, g), idx, getattr(y, g)) for g in _names(symbols.SymbolDecisions))
                )
            )
        else:
            out[name] = _put(x, idx, y)
    return _Spectral(**out)


SHORT_CORE_PERIODS = 2.0


def _halo_better(core: _Spectral, hk, halo_sp: _Spectral) -> np.ndarray:
    """(len(hk),) bool: the whole-extent measurement replaces the core's. It must still show
    bands (a halo of a neighbour's light or a non-separable smear does not) and be at least as
    precise (Cramer-Rao sigma). If the two frequencies disagree beyond 3 combined sigmas, one of
    the models failed: a core of fewer than ``SHORT_CORE_PERIODS`` periods is the suspect (the
    sinusoid fit of 1-2 periods of a clipped, blurred square wave is biased by more than its
    sigma: 2-4 % at 1.2 periods on the glare renders), a longer core is kept (on the phone-photo
    renders a halo disagreeing with a 4-period core was the one off, by 4 %)."""
    c = np.asarray(hk)
    nu_c, s_c, nu_h, s_h = core.nu[c], core.sigma_nu[c], halo_sp.nu, halo_sp.sigma_nu
    periods = core.nu[c] * (core.last[c] - core.first[c] + 1)
    agree = np.abs(nu_h - nu_c) <= 3.0 * np.hypot(s_c, s_h)
    short = periods < SHORT_CORE_PERIODS
    return halo_sp.modulated & np.where(agree, s_h <= s_c, short)


def _subset(a: _Spectral, idx) -> _Spectral:
    """The regions ``idx`` of ``a``."""
    out = {}
    for name in _names(_Spectral):
        x = getattr(a, name)
        if name == "dec":
            x = (
                None
                if x is None
                else symbols.SymbolDecisions(*(getattr(x, g)[idx] for g in _names(symbols.SymbolDecisions)))
            )
        else:
            x = x[idx]
        out[name] = x
    return _Spectral(**out)


def _put(x, idx, y):
    x = np.array(x, copy=True)
    x[idx] = y
    return x


def _spectral_frames(batches, p: FrameParams) -> list:
    """:func:`_spectral` of several frames' profile batches [(T, Y, W, radii)] (None: no regions):
    one call per padded length L (the frequency grid follows L, so each frame's regions see the
    grid of their own frame's batch), the same numbers as one call per frame."""
    out = [None] * len(batches)
    by_len: dict = {}
    for f, b in enumerate(batches):
        if b is not None:
            by_len.setdefault(b[0].shape[1], []).append(f)
    for fs in by_len.values():
        T, Y, W = (np.concatenate([batches[f][i] for f in fs]) for i in range(3))
        sp = _spectral(T, Y, W, [r for f in fs for r in batches[f][3]], p)
        first = 0
        for f in fs:
            k = len(batches[f][0])
            out[f] = _subset(sp, slice(first, first + k))
            first += k
    return out


def analyse(gray: np.ndarray, p: FrameParams, scale: float = 1.0):
    """Oriented frame -> (accepted region records, rejected region records). Internal units:
    oriented pixels (readout along rows). :func:`analyse_frames` of one frame."""
    return analyse_frames([(gray, scale)], p)[0]


def analyse_frames(frames, p: FrameParams) -> list:
    """Oriented frames [(gray, scale)] -> [(accepted region records, rejected region records)]
    per frame, each frame's as :func:`analyse` alone gives them; every stage runs over the
    regions of all frames at once (measurement stacks, spectra).

    Every region is measured on its core (the disc); the regions the core finds modulated whose
    light reaches beyond the disc (glare, scatter) are measured again over their whole extent,
    and those measurements replace the core ones (``band_lines`` against ``core_lines``)."""
    measured = measure_frames(frames, p.dark_band_rows, p.min_led_px)
    state = []  # per frame: (recs, rejected, T, Y, W, lens, radii) or None once done
    results = [None] * len(frames)
    for f, ((T, Y, W, lens), recs, rejected) in enumerate(measured):
        # a profile flat to within min_depth/4 about its linear trend holds no bands of any frequency
        # (steady illumination LED): reject it before the spectral stage
        if not recs:
            results[f] = ([], rejected)
            state.append(None)
            continue
        flat = _trend_rms_batch(Y, W, lens) < 0.25 * p.min_depth
        for rec, fl in zip(recs, flat, strict=True):
            if fl:
                rejected.append({**rec, "reason": "no band modulation (flat profile)"})
        if flat.all():
            results[f] = ([], rejected)
            state.append(None)
            continue
        keep = ~flat
        recs = [r for r, fl in zip(recs, flat, strict=True) if not fl]
        L = int(lens[keep].max())
        T, Y, W, lens = T[keep, :L], Y[keep, :L], W[keep, :L], lens[keep]
        state.append((recs, rejected, T, Y, W, lens, [r["outline"].radius for r in recs]))
    sps = _spectral_frames([None if s is None else (s[2], s[3], s[4], s[6]) for s in state], p)
    halo_in = [None] * len(frames)
    for f, st in enumerate(state):
        if st is None:
            continue
        recs, rejected, T, Y, W, lens, radii = st
        sp = sps[f]
        for k, rec in enumerate(recs):
            n = int(lens[k])
            rec["core_lines"] = rec["band_lines"] = (int(T[k, 0]), int(T[k, n - 1]), n)
            rec["core"] = (T[k, :n], Y[k, :n], W[k, :n])
        if p.whole_extent and sp.modulated.any():
            gray, scale = frames[f]
            idx = np.flatnonzero(sp.modulated)
            steady = [recs[k]["box"] for k in np.flatnonzero(~sp.modulated)]
            hps = _halo_profiles(gray, scale, recs, idx, [r["box"] for r in rejected] + steady, sp.nu)
            if hps:
                hk = sorted(hps)
                Th, Yh, Wh = frequency.pad_batch([(hps[k]["rows"], hps[k]["profile"], hps[k]["weight"]) for k in hk])
                halo_in[f] = (Th, Yh, Wh, [radii[k] for k in hk], hk, hps)
    shs = _spectral_frames([None if h is None else h[:4] for h in halo_in], p)
    for f, st in enumerate(state):
        if st is None:
            continue
        recs, rejected = st[0], st[1]
        sp = sps[f]
        if halo_in[f] is not None:
            hk, hps, sh = halo_in[f][4], halo_in[f][5], shs[f]
            good = np.flatnonzero(_halo_better(sp, hk, sh))
            if good.size:
                sp = _replace(sp, [hk[i] for i in good], _subset(sh, good))
            for i in good:
                recs[hk[i]]["band_lines"] = hps[hk[i]]["lines"]
                recs[hk[i]]["halo_px"] = hps[hk[i]]["rho_max"]
        results[f] = _finish(recs, rejected, sp, p)
    return results


def _finish(recs, rejected, sp: _Spectral, p: FrameParams):
    """A frame's records with their spectral decisions -> (accepted, rejected)."""
    dec = sp.dec
    accepted = []
    for k, rec in enumerate(recs):
        rec = dict(rec)
        del rec["core"]
        rec.update(
            nu=float(sp.nu[k]),
            freq_hz=float(sp.nu[k] / p.row_time_s),
            freq_sigma_hz=float(sp.sigma_nu[k] / p.row_time_s),
            depth=float(sp.amp[k]),
            fstat=float(sp.fstat[k]),
            rows=int(sp.n_rows[k]),
        )
        if not sp.modulated[k]:
            why = "a smooth brightness profile, " if sp.smooth[k] else ""
            rejected.append({**rec, "reason": f"no band modulation ({why}depth {sp.amp[k]:.3f}, F {sp.fstat[k]:.1f})"})
            continue
        if not p.binary:
            rec.update(_tone=(sp.tone_ll[k], float(sp.tone_ll_peak[k]), float(sp.tone_sigma[k]), _tone_lines(rec)))
        if p.binary:
            rec.update(
                symbol=int(dec.symbol[k]),
                confidence=float(dec.confidence[k]),
                boundary=bool(dec.boundary[k]),
                split_row=float(dec.split_row[k]),
                sym_top=int(dec.sym_top[k]),
                sym_bottom=int(dec.sym_bottom[k]),
                llr=float(dec.llr[k]),
                row_first=float(sp.first[k]),
                row_last=float(sp.last[k]),
            )
        accepted.append(rec)
    return accepted, rejected


RIM_SIGMAS = 1.0  # a disc record's lines within this many blur sigmas of its ends: the rim's (_tone_lines)


def _tone_lines(rec) -> float:
    """The lines of a region's band record that measure its modulation (for ``tone.MIN_PERIODS``):
    a whole-extent record all of its lines; a disc's core less ``RIM_SIGMAS`` sigmas of lens blur
    (``edge_sigma``) at each end. The record starts and ends at the disc's outline (its half-level
    contour); within a blur sigma of it a line holds less than 84 % of the disc's light and the
    rest is the rim's blurred edge, which over a short record is a bump the tone fit takes for
    part of a cycle (3 px of blur on 10-17 px discs: 6 of 80 IDs wrong at confidence >= 0.99)."""
    n = rec["band_lines"][2]
    if rec["band_lines"] != rec["core_lines"] or not math.isfinite(rec.get("edge_sigma", math.nan)):
        return float(n)
    return max(float(n) - 2.0 * RIM_SIGMAS * rec["edge_sigma"], 0.0)


def _public(rec: dict, readout_axis: str) -> dict:
    """Oriented internal record -> public dict in image coordinates."""
    out = rec["outline"]
    cx, cy = rec["cx"], rec["cy"]
    cov = rec["center_cov"]
    if readout_axis == "cols":
        cx, cy = cy, cx
        cov = cov[::-1, ::-1]
    d = {
        "center_px": [float(cx), float(cy)],
        "center_cov_px2": cov.tolist(),
        "radius_px": float(out.radius),
        "axes_px": [float(out.a), float(out.b)],
        "outline": out.kind,
        "outline_rms_px": float(out.rms_px),
        "freq_hz": rec["freq_hz"],
        "freq_sigma_hz": rec["freq_sigma_hz"],
        "level": float(rec["level"]),
        "depth": rec["depth"],
        "snr_f": rec["fstat"],
        "rows": rec["rows"],
        "band_lines": list(rec["band_lines"]),
        "core_lines": list(rec["core_lines"]),
        "sample_line": float(rec["cy"]),  # readout coordinate of the centre (time = line * row_time_s)
    }
    if "_tone" in rec:  # (for the track's tone likelihood; decode_recording removes it)
        d["_tone"] = rec["_tone"]
    if "symbol" in rec:
        d.update(
            symbol=None if rec["symbol"] < 0 else int(rec["symbol"]),
            confidence=rec["confidence"],
            boundary=rec["boundary"],
        )
        if rec["boundary"]:
            d["split"] = {
                "line": rec["split_row"],
                "before": rec["sym_top"],
                "after": rec["sym_bottom"],
                "first_line": rec["row_first"],
                "last_line": rec["row_last"],
            }
    return d


def decode_frame(
    image: np.ndarray,
    row_time_s: float,
    freqs_hz=(2000.0, 4000.0),
    *,
    scheme: str = "2fsook",
    readout_axis: str = "rows",
    exposure_s: float | None = None,
    min_led_px: float = 20.0,
    return_rejected: bool = False,
    **kw,
):
    """Decode one image: list of LED region dicts (image pixel coordinates).

    Each dict: center_px [x, y], radius_px, freq_hz (measured band frequency), symbol (0/1/None),
    confidence, boundary (bool; then ``split`` = {line, before, after}), depth, snr_f, rows.
    With ``return_rejected`` also the rejected candidates (with a ``reason``).
    """
    p = FrameParams(
        row_time_s=row_time_s,
        freqs_hz=tuple(float(f) for f in freqs_hz),
        scheme=scheme,
        readout_axis=readout_axis,
        exposure_s=exposure_s,
        min_led_px=min_led_px,
        **kw,
    )
    out = decode_frame_p(image, p, return_rejected=return_rejected)
    for d in out[0] if return_rejected else out:
        d.pop("_tone", None)
    return out


def decode_frame_p(image: np.ndarray, p: FrameParams, return_rejected: bool = False):
    """:func:`decode_frame` with its :class:`FrameParams` (the recording's); a batch of one of
    :func:`decode_frames_p`."""
    return decode_frames_p([image], p, return_rejected)[0]


def decode_frames_p(images, p: FrameParams, return_rejected: bool = False) -> list:
    """:func:`decode_frame_p` of several frames at once (each stage over all their regions):
    one entry per image, the same as decoding each alone."""
    heap.keep_heap()  # (glibc keeps the batch temporaries' pages: no page faults per batch)
    buf = frame_buffers()  # (the oriented frames live until this thread's next batch)
    oriented = [prepare(img, p.readout_axis, buf) for img in images]
    out = []
    for acc, rej in analyse_frames(oriented, p):
        leds = [_public(r, p.readout_axis) for r in acc]
        if not return_rejected:
            out.append(leds)
            continue
        rejected = []
        for r in rej:
            x0, y0, x1, y1 = r["box"]
            if p.readout_axis == "cols":
                x0, y0, x1, y1 = y0, x0, y1, x1
            rejected.append({"box_px": [x0, y0, x1, y1], "reason": r["reason"]})
        out.append((leds, rejected))
    return out

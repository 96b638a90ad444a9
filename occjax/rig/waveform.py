"""Measure LED waveforms from recorded pin edges (the simavr harness, or a logic analyser).

Edge times are in seconds (cycle / F_CPU for the harness). A channel's edges are the times at
which its pin changed and the level after each change. Nothing here knows the firmware's
internals: the expected waveform is the spec of docs/firmware.md (boundaries at t0 + k / rate,
subcarrier restarting at each boundary), the IDs come from ``occjax.protocol``.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from occjax.protocol import UNKNOWN, LineCode, StreamDecode, decode_stream, encode_stream


def split_edges(edges: np.ndarray, f_cpu: float = 16e6) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Harness records (cycle, pin, level) -> {pin: (times_s, levels)}."""
    out = {}
    for pin in np.unique(edges["pin"]):
        sel = edges[edges["pin"] == pin]
        out[int(pin)] = (sel["cycle"].astype(np.float64) / f_cpu, sel["level"].astype(np.int8))
    return out


@dataclasses.dataclass
class FskAnalysis:
    """Per-symbol measurement of one 2FSOOK channel.

    freq_hz[k]: subcarrier of symbol k from a linear fit of its edge times (NaN if < 2 edges);
    symbols[k]: nearest of f0/f1 (UNKNOWN if no estimate); freq_rel_err[k]: vs that nominal;
    boundary_err_s[k]: where the fitted edge grid of symbol k starts minus t0 + k / rate;
    half_period_rel_dev: largest |half-period / nominal - 1| inside any symbol;
    decode: occjax.protocol.decode_stream of the symbols; exact: symbols equal the packet stream of
    ``led_id`` from phase 0 (the first symbol after start is packet symbol 0)."""

    t0: float
    symbols: np.ndarray
    freq_hz: np.ndarray
    freq_rel_err: np.ndarray
    boundary_err_s: np.ndarray
    half_period_rel_dev: float
    duty: float
    decode: StreamDecode
    exact: bool | None


def _fit_grid(ts: np.ndarray, origin: float) -> tuple[float, float, float]:
    """Fit ts = a + b j with j the grid index from origin; returns (a, b, max rel dev of diffs)."""
    d = np.diff(ts)
    h = float((ts[-1] - ts[0]) / d.size)  # a channel's edges within a symbol are consecutive grid points
    j = np.round((ts - origin) / h)
    if np.unique(j).size < 2:
        return np.nan, np.nan, np.nan
    b, a = np.polyfit(j, ts, 1)
    dev = float(np.max(np.abs(d / b - 1.0))) if d.size else np.nan
    return float(a), float(b), dev


def analyse_fsk(
    times: np.ndarray,
    levels: np.ndarray,
    code: LineCode,
    n_symbols: int,
    *,
    t0: float | None = None,
    led_id: int | None = None,
) -> FskAnalysis:
    """Measure n_symbols symbols of one channel starting at t0 (default: its first edge)."""
    times = np.asarray(times, np.float64)
    if times.size < 2:
        raise ValueError("need at least two edges")
    t0 = float(times[0]) if t0 is None else float(t0)
    ts_sym = 1.0 / code.symbol_rate_hz
    # edges of a boundary sit within a few us of it; the last edge of the previous symbol may be
    # just before it (a truncated half-period), so the window opens only 5 us early
    tol = min(5e-6, 0.25 / (2.0 * max(code.f0_hz, code.f1_hz)))
    freq = np.full(n_symbols, np.nan)
    berr = np.full(n_symbols, np.nan)
    devs = []
    for k in range(n_symbols):
        b0 = t0 + k * ts_sym
        sel = times[(times >= b0 - tol) & (times < b0 + ts_sym - tol)]
        if sel.size < 2:
            continue
        a, b, dev = _fit_grid(sel, b0)
        if np.isfinite(b):
            freq[k] = 1.0 / (2.0 * b)
            berr[k] = a - b0
            devs.append(dev)
    logf = np.log(freq)
    nearer_f1 = np.abs(logf - np.log(code.f1_hz)) < np.abs(logf - np.log(code.f0_hz))
    sym = np.where(np.isfinite(freq), nearer_f1.astype(np.int8), UNKNOWN).astype(np.int8)
    nominal = np.where(sym == 1, code.f1_hz, code.f0_hz)
    rel = np.where(sym == UNKNOWN, np.nan, freq / nominal - 1.0)
    dec = decode_stream(sym, code)
    exact = None
    if led_id is not None:
        exact = bool(np.array_equal(sym, encode_stream(led_id, n_symbols, code, phase=0)))
    t_end = t0 + n_symbols * ts_sym
    return FskAnalysis(
        t0,
        sym,
        freq,
        rel,
        berr,
        float(np.nanmax(devs)) if devs else np.nan,
        duty_cycle(times, levels, t0, t_end),
        dec,
        exact,
    )


@dataclasses.dataclass
class ToneAnalysis:
    freq_hz: float
    half_period_rel_dev: float
    duty: float
    n_edges: int


def analyse_tone(times: np.ndarray, levels: np.ndarray, t_start: float, t_end: float) -> ToneAnalysis:
    sel = (times >= t_start) & (times < t_end)
    ts = times[sel]
    if ts.size < 3:
        raise ValueError("need at least three edges")
    a, b, dev = _fit_grid(ts, ts[0])
    return ToneAnalysis(1.0 / (2.0 * b), dev, duty_cycle(times, levels, t_start, t_end), int(ts.size))


def _level_at(times, levels, t, initial=0):
    k = np.searchsorted(times, t, side="right") - 1
    return np.where(k >= 0, levels[np.clip(k, 0, None)], initial)


def _cumulative_high(times, levels, t, initial=0):
    """Integral of the pin level from times[0] (or t) up to each t (seconds of 'high')."""
    times = np.asarray(times, np.float64)
    lv = np.asarray(levels, np.float64)
    seg = np.diff(times) * lv[:-1]
    c = np.concatenate([[0.0], np.cumsum(seg)])  # integral at each edge time
    t = np.asarray(t, np.float64)
    k = np.clip(np.searchsorted(times, t, side="right") - 1, 0, None)
    return c[k] + (t - times[k]) * lv[k] * (t >= times[0])


def duty_cycle(times, levels, t_start, t_end) -> float:
    """Fraction of [t_start, t_end) the pin is high."""
    c = _cumulative_high(times, levels, np.array([t_start, t_end]))
    return float((c[1] - c[0]) / (t_end - t_start))


@dataclasses.dataclass
class Flicker:
    """IES flicker metrics of the light waveform (LED light proportional to pin level).

    percent_flicker = 100 (max - min) / (max + min); flicker_index = area above the mean / total
    area, over one window. ``*_raw`` use the waveform itself (a 50 % square wave: 100 % and 0.5
    whatever its frequency); ``*_smoothed`` use it after a moving average over ``window_s``
    (default 10 ms, roughly the eye's integration at the ~100 Hz fusion limit), which is what a
    viewer can see of the symbol-rate variation."""

    percent_flicker_raw: float
    flicker_index_raw: float
    percent_flicker_smoothed: float
    flicker_index_smoothed: float
    duty: float
    window_s: float


def flicker(times, levels, t_start: float, t_end: float, window_s: float = 0.01, dt: float = 1e-5) -> Flicker:
    times = np.asarray(times, np.float64)
    levels = np.asarray(levels)
    d = duty_cycle(times, levels, t_start, t_end)
    lv = levels[(times >= t_start) & (times < t_end)]
    lo, hi = (0.0, 1.0) if lv.size and lv.min() != lv.max() else (float(d), float(d))
    pf_raw = 100.0 * (hi - lo) / (hi + lo) if hi + lo > 0 else 0.0
    fi_raw = 1.0 - d if pf_raw > 0 else 0.0  # square wave: area above mean (1-d)d over mean d
    t = np.arange(t_start + window_s, t_end, dt)
    c = _cumulative_high(times, levels, t) - _cumulative_high(times, levels, t - window_s)
    s = c / window_s
    mean = float(s.mean())
    pf_s = 100.0 * (s.max() - s.min()) / (s.max() + s.min()) if s.size else np.nan
    fi_s = float(np.clip(s - mean, 0, None).sum() / s.sum()) if s.size and s.sum() > 0 else np.nan
    return Flicker(pf_raw, fi_raw, float(pf_s), fi_s, d, window_s)


def busy_fraction(times, levels, t_start: float, t_end: float) -> float:
    """Fraction of time a probe pin (the firmware's ISR-busy pin) is high: the scheduler's CPU load."""
    return duty_cycle(times, levels, t_start, t_end)

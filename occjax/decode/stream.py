"""Per-track symbol streams and LED IDs.

One sampling symbol is sent per camera frame, but the transmitter's symbol clock is not the
camera's: it has an unknown phase and runs up to about +-1 % fast or slow. Each decoded region is
an *observation* ``(t, symbol)`` at the time its rows were read (``t = frame / fps + line *
row_time_s``); a region holding a symbol boundary gives two observations (the rows above and
below the change). For a hypothesised clock (rate offset ``eps``, phase ``phi``) observation
``t`` falls in symbol slot ``floor(t * R (1 + eps) + phi)``. Slots nobody observed are UNKNOWN
(a skipped symbol when the transmitter runs fast), slots observed twice merge (a repeated symbol
when it runs slow; disagreeing observations make the slot UNKNOWN). The hypotheses are searched on
a grid fine enough that the accumulated slot error over the track stays < 0.2 symbol; the
slot streams they produce are decoded by :func:`occjax.protocol.decode_stream` (ML over IDs and
packet phases with erasures), and the clock that explains the observations with the fewest
conflicts plus mismatches wins. When two equally good clocks give different IDs the track is
``ambiguous``: a wrong ID is never reported silently.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from occjax.protocol import UNKNOWN, LineCode, decode_stream


@dataclasses.dataclass(frozen=True)
class TrackDecode:
    status: str  # ok | ambiguous | inconsistent | insufficient
    led_id: int | None
    confidence: float
    best_id: int | None
    stream: np.ndarray  # slot stream that was decoded (int8, UNKNOWN = -1)
    clock_offset: float  # eps of the chosen clock hypothesis
    conflicts: int
    mismatches: int
    known: int
    alternatives: tuple


def slot_streams(t, sym, rate_hz: float, eps_max: float = 0.015, n_phase: int = 16):
    """All clock hypotheses at once. t (M,) s, sym (M,) in {0, 1}.

    Returns eps (H,), conflicts (H,), streams: list of H int8 arrays.
    """
    t = np.asarray(t, np.float64)
    sym = np.asarray(sym, np.int64)
    span = float(t.max() - t.min()) if t.size else 0.0
    n_eps = 2 * int(math.ceil(eps_max * rate_hz * span / 0.2)) + 1
    eps = np.linspace(-eps_max, eps_max, n_eps) if n_eps > 1 else np.zeros(1)
    phi = np.arange(n_phase) / n_phase
    E, P = np.meshgrid(eps, phi, indexing="ij")
    E, P = E.ravel(), P.ravel()
    slot = np.floor((t - t.min())[None, :] * rate_hz * (1 + E[:, None]) + P[:, None]).astype(np.int64)
    slot -= slot.min(axis=1, keepdims=True)
    S = int(slot.max()) + 1
    H = len(E)
    flat = (np.arange(H)[:, None] * S + slot).ravel()
    ones = np.bincount(flat, weights=np.broadcast_to(sym == 1, slot.shape).ravel(), minlength=H * S).reshape(H, S)
    zeros = np.bincount(flat, weights=np.broadcast_to(sym == 0, slot.shape).ravel(), minlength=H * S).reshape(H, S)
    conflict = (ones > 0) & (zeros > 0)
    st = np.where(conflict | ((ones == 0) & (zeros == 0)), UNKNOWN, np.where(ones > 0, 1, 0)).astype(np.int8)
    length = slot.max(axis=1) + 1
    streams = [st[h, : length[h]] for h in range(H)]
    return E, conflict.sum(axis=1), streams


def decode_track(
    t,
    sym,
    code: LineCode,
    *,
    candidate_ids=None,
    rate_hz: float | None = None,
    eps_max: float = 0.015,
    symbol_error_rate: float = 0.02,
    min_confidence: float = 0.99,
    max_streams: int = 64,
) -> TrackDecode:
    """ID of one track from its observations (see module docstring). At most ``max_streams``
    distinct slot streams (fewest conflicts first) are decoded."""
    rate = code.symbol_rate_hz if rate_hz is None else rate_hz
    t = np.asarray(t, np.float64)
    sym = np.asarray(sym, np.int64)
    if t.size < code.packet_length:
        return TrackDecode("insufficient", None, 0.0, None, sym.astype(np.int8), 0.0, 0, 0, int(t.size), ())
    eps, conflicts, streams = slot_streams(t, sym, rate, eps_max)
    best_key = None
    results = {}
    order = np.lexsort((np.abs(eps), conflicts))
    cmin = conflicts[order[0]]
    for h in order:
        if conflicts[h] > cmin + 2 or len(results) >= max_streams:
            break
        key = streams[h].tobytes()
        if key in results:
            continue
        d = decode_stream(
            streams[h],
            code,
            candidate_ids=candidate_ids,
            symbol_error_rate=symbol_error_rate,
            min_confidence=min_confidence,
        )
        score = int(conflicts[h]) + d.mismatches if d.status != "insufficient" else 10**9
        results[key] = (score, h, d)
        if best_key is None or score < results[best_key][0]:
            best_key = key
    score, h, d = results[best_key]
    status, led_id = d.status, d.led_id
    rivals = {r[2].best_id for r in results.values() if r[0] <= score and r[2].status in ("ok", "ambiguous")}
    if status == "ok" and len(rivals) > 1:
        status, led_id = "ambiguous", None
    return TrackDecode(
        status,
        led_id,
        d.confidence,
        d.best_id,
        streams[h],
        float(eps[h]),
        int(conflicts[h]),
        d.mismatches,
        d.known,
        d.alternatives,
    )

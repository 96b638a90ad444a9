"""Per-track symbol streams and LED IDs.

One sampling symbol is sent per camera frame, but the transmitter's symbol clock is not the
camera's: it has an unknown phase and runs up to about +-1 % fast or slow. Each decoded region is
an *observation* ``(t, symbol)`` at the time its rows were read (``t = frame / fps + line *
row_time_s``); a region holding a symbol boundary gives two observations (the rows above and
below the change). For a hypothesised clock (rate offset ``eps``, phase ``phi``) observation
``t`` falls in symbol slot ``floor(t * R (1 + eps) + phi)``: slots nobody observed are skipped
symbols (transmitter fast), slots observed twice repeated ones (transmitter slow). The clock grid
is fine enough that the accumulated slot error over the track stays < 0.2 symbol.

Every (clock, ID, packet phase) is scored at once by its mismatches with the observations, with
independent symbol errors of probability p: ``p^m (1-p)^(n-m)``; the ID posterior marginalises
clocks and phases (uniform priors). The best clock's slot stream (UNKNOWN where unobserved or
conflicting) is decoded by :func:`occjax.protocol.decode_stream` (ML over IDs and packet phases
with erasures, candidate IDs from the LED map), which must agree. A track is ``ok`` only if the
posterior is >= ``min_confidence`` and both agree; otherwise ``ambiguous`` (or ``inconsistent``
when no packet explains it): a wrong ID is never reported silently.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from occjax.protocol import UNKNOWN, LineCode, codebook, decode_stream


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
    alternatives: tuple  # ((id, log-likelihood relative to the best ID), ...) best first
    loglik: np.ndarray | None = None  # (I,) log posterior of each candidate ID (uniform prior)
    ids: np.ndarray | None = None  # (I,) the candidate IDs


def clock_slots(t, rate_hz: float, eps_max: float = 0.015, n_phase: int = 16):
    """Symbol slot of every observation under every clock hypothesis.

    t: (M,) s. Grid: offsets in +-eps_max fine enough that the accumulated slot error over the
    track stays < 0.2 symbol, ``n_phase`` phases. Returns eps (H,), slots (H, M) int64 (>= 0).
    """
    t = np.asarray(t, np.float64)
    span = float(t.max() - t.min()) if t.size else 0.0
    n_eps = 2 * int(math.ceil(eps_max * rate_hz * span / 0.2)) + 1
    eps = np.linspace(-eps_max, eps_max, n_eps) if n_eps > 1 else np.zeros(1)
    phi = np.arange(n_phase) / n_phase
    E, P = np.meshgrid(eps, phi, indexing="ij")
    E, P = E.ravel(), P.ravel()
    slot = np.floor((t - t.min())[None, :] * rate_hz * (1 + E[:, None]) + P[:, None]).astype(np.int64)
    return E, slot - slot.min(axis=1, keepdims=True)


def slot_stream(slots, sym):
    """One hypothesis' slot stream: (L,) int8 with UNKNOWN for unobserved or conflicting slots,
    and the number of conflicting slots."""
    sym = np.asarray(sym, np.int64)
    L = int(slots.max()) + 1
    ones = np.bincount(slots, weights=(sym == 1), minlength=L)
    zeros = np.bincount(slots, weights=(sym == 0), minlength=L)
    conflict = (ones > 0) & (zeros > 0)
    st = np.where(conflict | ((ones == 0) & (zeros == 0)), UNKNOWN, np.where(ones > 0, 1, 0)).astype(np.int8)
    return st, int(conflict.sum())


MAX_WINDOW_S = 20.0  # clock hypotheses grow with the span: long tracks are scored in windows


def _windows(t, max_span_s: float) -> list[np.ndarray]:
    """Split observation indices (time order) into consecutive windows of span <= max_span_s."""
    order = np.argsort(t, kind="stable")
    ts = t[order]
    k = np.floor((ts - ts[0]) / max_span_s).astype(np.int64)
    return [order[k == j] for j in np.unique(k)]


def _score_window(t, sym, book, rate, eps_max, p):
    """Log-likelihood per ID (I,), min mismatches per (clock, ID) (H, I), eps (H,), slots (H, M)."""
    eps, slots = clock_slots(t, rate, eps_max)
    H, M = slots.shape
    P = book.shape[1]
    res = slots % P
    flat = (np.arange(H)[:, None] * P + res).ravel()
    c1 = np.bincount(flat, weights=np.broadcast_to(sym == 1, res.shape).ravel(), minlength=H * P).reshape(H, P)
    c0 = np.bincount(flat, weights=np.broadcast_to(sym == 0, res.shape).ravel(), minlength=H * P).reshape(H, P)
    shift = (np.arange(P)[None, :] + np.arange(P)[:, None]) % P  # [phase, residue] -> packet index
    bs = book[:, shift]  # (I, phase, residue)
    mism = np.einsum("hr,ipr->hip", c1, 1.0 - bs) + np.einsum("hr,ipr->hip", c0, bs)  # (H, I, phase)
    ll = mism * math.log(p) + (M - mism) * math.log1p(-p)
    per_id = np.logaddexp.reduce(ll.transpose(1, 0, 2).reshape(book.shape[0], -1), axis=1)
    return per_id, mism.min(axis=2), eps, slots


def decode_track(
    t,
    sym,
    code,
    *,
    candidate_ids=None,
    rate_hz: float | None = None,
    eps_max: float = 0.015,
    symbol_error_rate: float = 0.02,
    min_confidence: float = 0.99,
    max_window_s: float = MAX_WINDOW_S,
) -> TrackDecode:
    """ID of one track from its observations (see module docstring). code: a
    :class:`occjax.protocol.LineCode` (2FSOOK), or a binary scheme
    (:class:`occjax.modulation.binary.BinaryScheme`: its ``codebook``, ``packet_length``, ``n_ids``
    and its own ``decode_stream``, which may be None: then the codebook likelihood alone decides).

    Every (clock hypothesis, ID, packet phase) is scored at once by its mismatches with the
    observations (counts of 0s and 1s per slot residue modulo the packet length). The number of
    clock hypotheses grows with the track's span, so a long track is scored in windows of at most
    ``max_window_s``, each marginalising its own clock and phase, and the windows' likelihoods
    multiply: memory and time stay linear in the track length. The best window's slot stream is
    then decoded by :func:`occjax.protocol.decode_stream`, which must agree.
    """
    rate = code.symbol_rate_hz if rate_hz is None else rate_hz
    t = np.asarray(t, np.float64)
    sym = np.asarray(sym, np.int64)
    if t.size < code.packet_length:
        return TrackDecode("insufficient", None, 0.0, None, sym.astype(np.int8), 0.0, 0, 0, int(t.size), ())
    ids = np.arange(code.n_ids) if candidate_ids is None else np.unique(np.asarray(candidate_ids, np.int64))
    book = (codebook(code)[ids] if isinstance(code, LineCode) else code.codebook(ids)).astype(np.float64)  # (I, P)
    p = float(np.clip(symbol_error_rate, 1e-9, 0.5))
    windows = _windows(t, max_window_s)
    scored = [_score_window(t[w], sym[w], book, rate, eps_max, p) for w in windows]
    per_id = np.sum([sc[0] for sc in scored], axis=0)
    post = np.exp(per_id - np.logaddexp.reduce(per_id))
    order = np.argsort(-post)
    best = int(order[0])
    m_best = int(sum(sc[1][:, best].min() for sc in scored))
    main = int(np.argmax([len(w) for w in windows]))  # the stream check runs on the longest window
    _, m_hw, eps, slots = scored[main]
    m_h = m_hw[:, best]
    cand = np.nonzero(m_h == m_h.min())[0]
    h = int(cand[np.argmin(np.abs(eps[cand]))])
    stream, n_conf = slot_stream(slots[h], sym[windows[main]])
    if isinstance(code, LineCode):
        d = decode_stream(
            stream, code, candidate_ids=ids, symbol_error_rate=symbol_error_rate, min_confidence=min_confidence
        )
    else:  # a scheme (occjax.modulation.binary.BinaryScheme): its own stream reader, if it has one
        d = code.decode_stream(stream, ids, symbol_error_rate=symbol_error_rate, min_confidence=min_confidence)
    M = int(t.size)
    conf = float(post[best])
    lpost = per_id - np.logaddexp.reduce(per_id)
    alts = tuple((int(ids[k]), float(per_id[k] - per_id[best])) for k in order[:4])
    if m_best > 0.25 * M:
        status = "inconsistent"
    elif conf < min_confidence or (d is not None and (d.status != "ok" or d.led_id != int(ids[best]))):
        status = "ambiguous" if d is None or d.status != "inconsistent" else "inconsistent"
    else:
        status = "ok"
    return TrackDecode(
        status,
        int(ids[best]) if status == "ok" else None,
        conf,
        int(ids[best]),
        stream,
        float(eps[h]),
        n_conf,
        m_best,
        M,
        alts,
        lpost,
        ids,
    )

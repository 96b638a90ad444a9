"""The 2FSOOK line code: the one definition shared by simulator, decoder and firmware.

Sampling symbols are sent one per camera frame; symbol 0 is the f0 subcarrier (2 kHz), symbol 1
is f1 (4 kHz). Two framings:

``paper`` (Le & Jang 2019, Table 2)
    packet = sync ``00`` + Manchester(ID, MSB first) with data bit 1 -> ``10``, 0 -> ``01``.
    For a packet repeated back to back a misaligned reading can also be a valid packet, so some
    IDs are ambiguous (:func:`ambiguous_ids` finds them by enumeration).

``robust`` (ours)
    packet = sync ``0001`` + Manchester(ID bits + one even-parity bit). Manchester data never holds
    three equal symbols in a row, so the run of three or more zeros that ends at sync symbol 2 occurs
    once per packet at every alignment: the framing is unambiguous for every ID (tested by
    enumeration), and the parity bit turns a swapped Manchester pair into a detected error.

Symbol streams use ``int8`` with ``0``, ``1`` and :data:`UNKNOWN` (``-1``) for an erasure.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Literal

import numpy as np

UNKNOWN = -1
FRAMINGS = ("paper", "robust")
PAPER_SYNC = (0, 0)
ROBUST_SYNC = (0, 0, 0, 1)
VECTORS_PATH = Path(__file__).resolve().parent.parent / "tests" / "vectors" / "line_code.json"


@dataclasses.dataclass(frozen=True)
class LineCode:
    """Parameters of the line code and its subcarriers (paper defaults)."""

    f0_hz: float = 2000.0
    f1_hz: float = 4000.0
    symbol_rate_hz: float = 20.0
    id_bits: int = 5
    framing: Literal["paper", "robust"] = "paper"

    def __post_init__(self):
        if self.framing not in FRAMINGS:
            raise ValueError(f"framing must be one of {FRAMINGS}, got {self.framing!r}")
        if not 1 <= int(self.id_bits) <= 16:
            raise ValueError(f"id_bits must be in 1..16, got {self.id_bits}")
        if not (self.f0_hz > 0 and self.f1_hz > 0 and self.f0_hz != self.f1_hz):
            raise ValueError(f"need two distinct positive subcarriers, got {self.f0_hz}, {self.f1_hz}")
        if not self.symbol_rate_hz > 0:
            raise ValueError(f"symbol_rate_hz must be positive, got {self.symbol_rate_hz}")

    @property
    def n_ids(self) -> int:
        return 1 << self.id_bits

    @property
    def packet_length(self) -> int:
        """Symbols per packet: 12 for the paper's 5-bit IDs, 16 for robust."""
        if self.framing == "paper":
            return len(PAPER_SYNC) + 2 * self.id_bits
        return len(ROBUST_SYNC) + 2 * (self.id_bits + 1)

    def frequency_of(self, symbol: int) -> float:
        """Subcarrier frequency in Hz of sampling symbol 0 or 1."""
        return self.f1_hz if symbol else self.f0_hz


def _bits_msb_first(value: int, n_bits: int) -> list[int]:
    return [(value >> (n_bits - 1 - k)) & 1 for k in range(n_bits)]


def _manchester(bits: list[int]) -> list[int]:
    out: list[int] = []
    for b in bits:
        out.extend((1, 0) if b else (0, 1))
    return out


def encode_packet(led_id: int, code: LineCode = LineCode()) -> np.ndarray:
    """Symbols of one packet for ``led_id``: shape (code.packet_length,), int8."""
    if not 0 <= int(led_id) < code.n_ids:
        raise ValueError(f"LED ID {led_id} does not fit in {code.id_bits} bits")
    bits = _bits_msb_first(int(led_id), code.id_bits)
    if code.framing == "paper":
        symbols = list(PAPER_SYNC) + _manchester(bits)
    else:
        parity = sum(bits) & 1
        symbols = list(ROBUST_SYNC) + _manchester(bits + [parity])
    return np.asarray(symbols, dtype=np.int8)


def encode_stream(led_id: int, n_symbols: int, code: LineCode = LineCode(), phase: int = 0) -> np.ndarray:
    """``n_symbols`` of the packet repeated back to back, starting at packet symbol ``phase``."""
    packet = encode_packet(led_id, code)
    idx = (np.arange(n_symbols) + phase) % len(packet)
    return packet[idx]


def codebook(code: LineCode = LineCode()) -> np.ndarray:
    """All packets: shape (n_ids, packet_length), int8; row i is the packet of ID i."""
    return np.stack([encode_packet(i, code) for i in range(code.n_ids)])


def parse_packet(symbols: np.ndarray, code: LineCode = LineCode()) -> int | None:
    """Read one aligned packet (sync first) as the receiver of the framing would; None if invalid."""
    s = [int(v) for v in np.asarray(symbols).ravel()]
    if len(s) != code.packet_length:
        return None
    sync = PAPER_SYNC if code.framing == "paper" else ROBUST_SYNC
    if tuple(s[: len(sync)]) != sync:
        return None
    pairs = [tuple(s[k : k + 2]) for k in range(len(sync), len(s), 2)]
    if any(p not in ((1, 0), (0, 1)) for p in pairs):
        return None
    bits = [1 if p == (1, 0) else 0 for p in pairs]
    if code.framing == "robust":
        *bits, parity = bits
        if (sum(bits) & 1) != parity:
            return None
    value = 0
    for b in bits:
        value = (value << 1) | b
    return value


def cyclic_readings(led_id: int, code: LineCode = LineCode()) -> dict[int, int]:
    """Every alignment of the repeated packet of ``led_id`` that parses as a valid packet.

    Returns {shift: decoded ID}; shift 0 is the true alignment. More than one entry, or an entry
    with another ID, means a receiver that synchronises on the first valid packet can be wrong.
    """
    packet = encode_packet(led_id, code)
    out = {}
    for shift in range(len(packet)):
        value = parse_packet(np.roll(packet, -shift), code)
        if value is not None:
            out[shift] = value
    return out


def ambiguous_ids(code: LineCode = LineCode()) -> list[int]:
    """IDs whose repeated packet also reads as a different ID at some other alignment."""
    return [i for i in range(code.n_ids) if set(cyclic_readings(i, code).values()) != {i}]


def safe_ids(code: LineCode = LineCode()) -> list[int]:
    """IDs that decode to themselves at every valid alignment (all IDs for ``robust``)."""
    bad = set(ambiguous_ids(code))
    return [i for i in range(code.n_ids) if i not in bad]


@dataclasses.dataclass(frozen=True)
class StreamDecode:
    """Result of decoding a symbol stream.

    ``status`` is ``"ok"``, ``"ambiguous"`` (two IDs explain the stream about equally well),
    ``"inconsistent"`` (no packet explains it within the error budget) or ``"insufficient"``
    (fewer known symbols than one packet). ``led_id`` is None unless status is ``"ok"``.
    """

    status: str
    led_id: int | None
    confidence: float
    best_id: int | None
    phase: int | None
    mismatches: int
    known: int
    alternatives: tuple[tuple[int, float], ...]


def decode_stream(
    symbols,
    code: LineCode = LineCode(),
    candidate_ids=None,
    symbol_error_rate: float = 0.02,
    min_confidence: float = 0.99,
    max_error_fraction: float = 0.25,
) -> StreamDecode:
    """Maximum-likelihood ID of a cyclic symbol stream with erasures and errors.

    Every (ID, phase) of the codebook is scored by its number of mismatches ``m`` over the ``n``
    known symbols; with independent symbol errors of probability ``p`` the likelihood is
    ``p**m (1-p)**(n-m)``. Summing over phases and normalising over the candidate IDs (uniform
    prior) gives each ID's posterior; ``confidence`` is that of the best ID.

    symbols: (L,) ints in {0, 1, UNKNOWN}. candidate_ids: restrict to these IDs (e.g. the LED map).
    """
    s = np.asarray(symbols, dtype=np.int64).ravel()
    if np.any((s != 0) & (s != 1) & (s != UNKNOWN)):
        raise ValueError("symbols must be 0, 1 or UNKNOWN (-1)")
    ids = np.arange(code.n_ids) if candidate_ids is None else np.unique(np.asarray(candidate_ids, dtype=np.int64))
    if ids.size == 0 or ids.min() < 0 or ids.max() >= code.n_ids:
        raise ValueError(f"candidate_ids must be non-empty and in 0..{code.n_ids - 1}")
    P = code.packet_length
    known = s != UNKNOWN
    n = int(known.sum())
    if n < P or len(s) < P:
        return StreamDecode("insufficient", None, 0.0, None, None, 0, n, ())
    book = codebook(code)[ids]  # (I, P)
    phases = np.arange(P)
    idx = (np.arange(len(s))[None, :] + phases[:, None]) % P  # (P, L)
    expected = book[:, idx]  # (I, P, L)
    mism = ((expected != s[None, None, :]) & known[None, None, :]).sum(-1)  # (I, P)
    p = float(np.clip(symbol_error_rate, 1e-9, 0.5))
    loglik = mism * math.log(p) + (n - mism) * math.log1p(-p)
    per_id = np.logaddexp.reduce(loglik, axis=1)
    post = np.exp(per_id - np.logaddexp.reduce(per_id))
    order = np.argsort(-post)
    best = int(order[0])
    best_phase = int(np.argmin(mism[best]))
    m_best = int(mism[best, best_phase])
    alts = tuple((int(ids[k]), float(post[k])) for k in order[:3])
    conf = float(post[best])
    if m_best > max_error_fraction * n:
        status = "inconsistent"
    elif conf < min_confidence:
        status = "ambiguous"
    else:
        status = "ok"
    return StreamDecode(
        status, int(ids[best]) if status == "ok" else None, conf, int(ids[best]), best_phase, m_best, n, alts
    )


def test_vectors(id_bits: int = 5) -> dict:
    """The shared test vectors: ID -> packet symbols for both framings (firmware must match)."""
    out = {"format": "occjax-line-code-vectors/1", "id_bits": id_bits, "framings": {}}
    for framing in FRAMINGS:
        code = LineCode(id_bits=id_bits, framing=framing)
        out["framings"][framing] = {
            "packet_length": code.packet_length,
            "ambiguous_ids": ambiguous_ids(code),
            "packets": {str(i): "".join(str(int(v)) for v in encode_packet(i, code)) for i in range(code.n_ids)},
        }
    return out


def write_test_vectors(path: Path = VECTORS_PATH) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(test_vectors(), indent=1) + "\n")
    return path


if __name__ == "__main__":  # python -m occjax.protocol  (re-generates the shared vectors)
    print(write_test_vectors())

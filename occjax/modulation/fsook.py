"""2FSOOK (Le & Jang 2019): Manchester-coded IDs with a sync word on f0/f1 subcarriers, one symbol
per camera frame; the line code itself is :mod:`occjax.protocol`."""

from __future__ import annotations

from occjax.protocol import FRAMINGS, LineCode, codebook, decode_stream, encode_packet

from . import number
from .binary import BinaryScheme


class FSOOKScheme(BinaryScheme):
    name = "2fsook"

    def __init__(self, code: LineCode = LineCode()):
        self.code = code
        self.f0_hz, self.f1_hz = code.f0_hz, code.f1_hz
        self.n_ids = code.n_ids

    @property
    def symbol_rate_hz(self):
        return self.code.symbol_rate_hz

    @classmethod
    def from_meta(cls, mod, leds, fail):
        framing = mod.get("framing", "paper")
        if framing not in FRAMINGS:
            fail("modulation.framing", f"must be one of {FRAMINGS}, got {framing!r}")
        kw = {}
        for k in ("f0_hz", "f1_hz", "symbol_rate_hz"):
            if k in mod:
                kw[k] = number(fail, f"modulation.{k}", mod[k])
        if "id_bits" in mod:
            kw["id_bits"] = number(fail, "modulation.id_bits", mod["id_bits"], integer=True)
        try:
            return cls(LineCode(framing=framing, **kw))
        except ValueError as exc:
            fail("modulation", str(exc))

    def meta(self):
        c = self.code
        return {
            "scheme": self.name,
            "f0_hz": c.f0_hz,
            "f1_hz": c.f1_hz,
            "symbol_rate_hz": c.symbol_rate_hz,
            "id_bits": c.id_bits,
            "framing": c.framing,
        }

    def check_id(self, led_id):
        if led_id >= self.code.n_ids:
            return f"{led_id} does not fit in id_bits={self.code.id_bits}"
        return None

    def packet(self, led_id):
        return encode_packet(led_id, self.code)

    @property
    def packet_length(self):
        return self.code.packet_length

    def codebook(self, ids):
        return codebook(self.code)[list(ids)]

    def decode_stream(self, stream, candidate_ids, *, symbol_error_rate, min_confidence):
        return decode_stream(
            stream, self.code, candidate_ids=candidate_ids, symbol_error_rate=symbol_error_rate,
            min_confidence=min_confidence,
        )  # fmt: skip

"""NRZ 2-FSK: a 7-symbol Barker sync word followed by the ID's bits, NRZ (symbol = bit), on two
subcarriers, one symbol per symbol period. A third scheme beside 2FSOOK and tones, to show that a
scheme is one module: it is rendered by the simulator and decoded by the decoder through
:class:`occjax.modulation.ModulationScheme` alone (tests/test_modulation.py).

The Barker-7 word ``1110010`` has cyclic autocorrelation sidelobes of -1 against a peak of 7, so
the packet's start is found at every alignment; decoding is the shared codebook likelihood over
clock and packet phase (:func:`occjax.decode.stream.decode_track`)."""

from __future__ import annotations

import numpy as np

from . import number
from .binary import BinaryScheme

BARKER7 = (1, 1, 1, 0, 0, 1, 0)


class NRZScheme(BinaryScheme):
    name = "nrz"

    def __init__(self, f0_hz=2000.0, f1_hz=4000.0, symbol_rate_hz=20.0, id_bits=5):
        if not (f0_hz > 0 and f1_hz > 0 and f0_hz != f1_hz and symbol_rate_hz > 0 and 1 <= id_bits <= 16):
            raise ValueError(f"nrz: bad parameters f0={f0_hz}, f1={f1_hz}, rate={symbol_rate_hz}, id_bits={id_bits}")
        self.f0_hz, self.f1_hz, self._rate, self.id_bits = (
            float(f0_hz),
            float(f1_hz),
            float(symbol_rate_hz),
            int(id_bits),
        )
        self.n_ids = 1 << self.id_bits

    @property
    def symbol_rate_hz(self):
        return self._rate

    @classmethod
    def from_meta(cls, mod, leds, fail):
        kw = {}
        for k in ("f0_hz", "f1_hz", "symbol_rate_hz", "id_bits"):
            if k in mod:
                kw[k] = number(fail, f"modulation.{k}", mod[k], integer=k == "id_bits")
        try:
            return cls(**kw)
        except ValueError as exc:
            fail("modulation", str(exc))

    def meta(self):
        return {"scheme": self.name, "f0_hz": self.f0_hz, "f1_hz": self.f1_hz,
                "symbol_rate_hz": self._rate, "id_bits": self.id_bits}  # fmt: skip

    def check_id(self, led_id):
        return None if led_id < self.n_ids else f"{led_id} does not fit in id_bits={self.id_bits}"

    def packet(self, led_id):
        bits = [(int(led_id) >> (self.id_bits - 1 - k)) & 1 for k in range(self.id_bits)]
        return np.array(BARKER7 + tuple(bits), np.int8)

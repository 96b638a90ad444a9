"""Schemes whose LEDs send binary symbols on two subcarriers, one symbol per symbol period, as a
packet repeated back to back (2FSOOK and NRZ): the waveform, the per-region symbols and the
track decoder (:func:`occjax.decode.stream.decode_track` over the scheme's codebook) are shared;
a subclass defines the packet."""

from __future__ import annotations

import abc
import math

import numpy as np

from . import ModulationScheme, track_fields


class BinaryScheme(ModulationScheme):
    """Subclasses set f0_hz, f1_hz, symbol_rate_hz, n_ids and define :meth:`packet`."""

    f0_hz: float
    f1_hz: float

    @abc.abstractmethod
    def packet(self, led_id: int) -> np.ndarray:
        """The symbols (0/1) of LED ``led_id``'s packet."""

    @property
    def packet_length(self) -> int:
        return len(self.packet(0))

    def codebook(self, ids) -> np.ndarray:
        """(I, P) packets of the IDs ``ids``."""
        return np.array([self.packet(int(i)) for i in ids], np.int8)

    def decode_stream(self, stream, candidate_ids, *, symbol_error_rate, min_confidence):
        """A second, independent reading of the best clock's slot stream (:class:`occjax.protocol.StreamDecode`-like
        with ``status``, ``led_id``), or None when the scheme has none."""
        return None

    @property
    def frequencies_hz(self):
        return (self.f0_hz, self.f1_hz)

    @property
    def symbol_freqs_hz(self):
        return (self.f0_hz, self.f1_hz)

    def waveform(self, led_id, clock, rng):
        from occjax.sim.waveform import FSOOK

        P = self.packet_length
        code = getattr(self, "code", self)  # (2FSOOK: its LineCode)
        return FSOOK(led_id, code, clock, int(rng.integers(P)), float(rng.uniform()), packet=self.packet(led_id))

    def track_evidence(self, obs, ids, *, fps, row_time_s, eps_max):
        from occjax.decode.stream import decode_track

        r = decode_track(obs["t"], obs["s"], self, candidate_ids=ids, eps_max=eps_max, rate_hz=self.symbol_rate_hz)
        entry = track_fields(r)
        entry.update(
            symbols_known=r.known,
            mismatches=r.mismatches,
            clock_offset=r.clock_offset,
            stream="".join("?" if v < 0 else str(int(v)) for v in r.stream),
            freq0_hz=float(np.median(obs["f_sym"][0])) if obs["f_sym"][0] else None,
            freq1_hz=float(np.median(obs["f_sym"][1])) if obs["f_sym"][1] else None,
        )
        if r.status == "ok":
            # an ID decoded with confidence: its log posterior over the candidate IDs, and "none"
            # at the posterior mass it leaves (a region with this stream is someone else)
            pos = {int(v): k for k, v in enumerate(r.ids)}
            lp = np.array([r.loglik[pos[i]] if i in pos else -np.inf for i in ids])
            entry["_evidence"] = (lp, math.log(max(1.0 - r.confidence, 1e-300)))
        return entry

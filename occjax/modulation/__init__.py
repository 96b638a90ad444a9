"""Modulation schemes: what a transmitter sends and how a receiver turns it back into LED IDs.

One protocol, :class:`ModulationScheme`, for everything that depends on the scheme:

* the recording: parsing and validating ``meta.json``'s ``modulation`` block and the per-LED
  fields it needs (:meth:`~ModulationScheme.from_meta`, :meth:`~ModulationScheme.meta`,
  :meth:`~ModulationScheme.led_meta`, :meth:`~ModulationScheme.check_id`);
* the simulator: the waveform an LED emits given its ID and clock
  (:meth:`~ModulationScheme.waveform`, an :class:`occjax.sim.waveform.Waveform`);
* the decoder: the band frequencies a frame may hold (``frequencies_hz``), whether regions carry
  binary symbols on two subcarriers (``symbol_freqs_hz``; then :mod:`occjax.decode.symbols` gives
  each region's symbol likelihoods), and how a track's observations become ID log-likelihoods
  (:meth:`~ModulationScheme.track_evidence`).

Schemes: ``"2fsook"`` (:mod:`.fsook`), ``"tone"`` (:mod:`.tone`), ``"nrz"`` (:mod:`.nrz`). A new
scheme is one module with a subclass, and one entry in :data:`SCHEMES`.
"""

from __future__ import annotations

import abc
from collections.abc import Callable
from typing import ClassVar, NoReturn

Fail = Callable[[str, str], NoReturn]  # fail(field, message): raise naming the meta.json field


class ModulationScheme(abc.ABC):
    """A modulation scheme's parameters and behaviour (see the module docstring)."""

    name: ClassVar[str]
    #: per-frame IDs come from the frame's joint assignment at this posterior (tones), or None:
    #: the track's own decision stands and the assignment only removes double claims
    frame_min_confidence: ClassVar[float | None] = None

    # -- recording --------------------------------------------------------------------------
    @classmethod
    @abc.abstractmethod
    def from_meta(cls, mod: dict, leds: list[dict], fail: Fail) -> ModulationScheme:
        """Parse the ``modulation`` block (and the LEDs' fields it needs); ``fail`` on bad input."""

    @abc.abstractmethod
    def meta(self) -> dict:
        """The ``modulation`` block for meta.json (``scheme`` included)."""

    def led_meta(self, led_id: int) -> dict:
        """Extra meta.json fields of LED ``led_id`` (e.g. its tone)."""
        return {}

    def check_id(self, led_id: int) -> str | None:
        """Why ``led_id`` cannot be sent by this scheme, or None."""
        return None

    # -- simulator --------------------------------------------------------------------------
    @abc.abstractmethod
    def waveform(self, led_id: int, clock, rng):
        """The LED's emitted waveform (:class:`occjax.sim.waveform.Waveform`) with its random phases."""

    # -- decoder ----------------------------------------------------------------------------
    @property
    @abc.abstractmethod
    def frequencies_hz(self) -> tuple[float, ...]:
        """The band frequencies a frame may hold (Hz)."""

    @property
    def symbol_freqs_hz(self) -> tuple[float, float] | None:
        """(f0, f1) when each region carries one binary symbol on these subcarriers, else None."""
        return None

    @property
    def symbol_rate_hz(self) -> float | None:
        return None

    @abc.abstractmethod
    def track_evidence(self, obs: dict, ids: list[int], *, fps: float, row_time_s: float, eps_max: float) -> dict:
        """A track's ID from its observations: a dict of its fields (``id``, ``status``,
        ``confidence``, ``alternatives`` ...), with ``_evidence`` = (log-likelihood over ``ids``
        (I,), log-likelihood of "none of them") for the frame assignment when the track may claim an ID.

        obs: ``t`` (s), ``s`` (symbols), ``f`` (Hz), ``fs`` (their sigmas), ``level``, ``lines``
        (measured lines per region), ``n``, ``f_sym``."""


def track_fields(r) -> dict:
    """The fields every track decoder reports, from its result ``r`` (id, status, confidence,
    best_id, alternatives)."""
    return dict(
        id=r.led_id,
        status=r.status,
        confidence=r.confidence,
        best_id=r.best_id,
        alternatives=[list(a) for a in r.alternatives],
    )


def number(fail: Fail, field: str, value, *, integer: bool = False) -> float | int:
    """A positive finite number from meta.json (``fail`` names the field otherwise)."""
    import math

    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
        fail(field, f"expected a positive number, got {value!r}")
    if integer and int(value) != value:
        fail(field, f"expected an integer, got {value!r}")
    return int(value) if integer else float(value)


def _registry() -> dict[str, type[ModulationScheme]]:
    from .fsook import FSOOKScheme
    from .nrz import NRZScheme
    from .tone import ToneScheme

    return {s.name: s for s in (FSOOKScheme, ToneScheme, NRZScheme)}


SCHEMES: dict[str, type[ModulationScheme]] = _registry()


def scheme_from_meta(mod: dict, leds: list[dict], fail: Fail) -> ModulationScheme:
    """The scheme named by ``mod["scheme"]``, parsed from the recording."""
    name = mod.get("scheme")
    if name not in SCHEMES:
        fail("modulation.scheme", f"must be one of {tuple(SCHEMES)}, got {name!r}")
    return SCHEMES[name].from_meta(mod, leds, fail)


def scheme_of(rec) -> ModulationScheme:
    """A recording's scheme: ``rec.modulation``, or, for an object with only the older attributes
    (``scheme``, ``line_code``, ``leds`` with ``tone_hz``), the scheme they describe."""
    mod = getattr(rec, "modulation", None)
    if mod is not None:
        return mod

    def fail(field, msg):
        raise ValueError(f"{field}: {msg}")

    block = {"scheme": rec.scheme}
    code = getattr(rec, "line_code", None)
    if code is not None:
        block.update(f0_hz=code.f0_hz, f1_hz=code.f1_hz, symbol_rate_hz=code.symbol_rate_hz, id_bits=code.id_bits,
                     framing=code.framing)  # fmt: skip
    return scheme_from_meta(block, list(rec.leds), fail)

"""Continuous-time LED drive waveforms and their exact exposure integrals.

Every LED has its own clock. LED time ``tau`` relates to camera time ``t`` (seconds, the camera's
frame clock) by ``tau = (t - t0_s) * (1 + offset)``: ``offset`` is the fractional frequency error
of the LED oscillator against the camera (up to +-1% for the paper's microcontroller LEDs) and
``t0_s`` the camera time at which the LED clock reads zero (a random phase). All frequencies and the
symbol rate are nominal in LED time, so the camera sees them scaled by ``1 + offset``.

The LED is a phase-continuous 50%-duty square wave: the carrier phase ``phi`` (cycles) is the
integral of the instantaneous frequency and the LED is on while ``frac(phi) < 1/2``. Its
cumulative on-phase is ``G(phi) = floor(phi)/2 + min(frac(phi), 1/2)``, so within a stretch of
constant frequency ``f`` the on-time between phases ``phi_a`` and ``phi_b`` is
``(G(phi_b) - G(phi_a)) / f``. Exposure integrals are exact (no point sampling).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from occjax.protocol import UNKNOWN, LineCode, encode_packet


def on_phase(phi):
    """Cumulative on-phase G(phi) of a 50% square wave that is on for frac(phi) in [0, 1/2)."""
    phi = np.asarray(phi, dtype=np.float64)
    fl = np.floor(phi)
    return 0.5 * fl + np.minimum(phi - fl, 0.5)


@dataclasses.dataclass(frozen=True)
class Clock:
    """LED clock against the camera clock: tau = (t - t0_s) * (1 + offset)."""

    offset: float = 0.0
    t0_s: float = 0.0

    def led_time(self, t):
        return (np.asarray(t, dtype=np.float64) - self.t0_s) * (1.0 + self.offset)

    def camera_time(self, tau):
        return np.asarray(tau, dtype=np.float64) / (1.0 + self.offset) + self.t0_s


class Waveform:
    """Base class. Subclasses give the on-time (camera seconds) of exposure windows."""

    kind = "constant"
    clock = Clock()

    def exposure_on_time(self, t_start, exposure_s):
        """On-time (s, camera clock) of the LED within [t_start, t_start + exposure_s]. (N,) -> (N,)."""
        raise NotImplementedError

    def state(self, t):
        """Instantaneous LED level (0..1) at camera time t (point sample; for checks and plots)."""
        raise NotImplementedError

    def symbol_index(self, t):
        """Index of the symbol being sent at camera time t ((N,) int64); 0 where not modulated."""
        return np.zeros(np.shape(t), dtype=np.int64)

    def symbol_value(self, k):
        """Sampling symbol (0/1) of symbol index k; UNKNOWN (-1) where not modulated."""
        return np.full(np.shape(k), UNKNOWN, dtype=np.int64)

    def frequency_of_index(self, k):
        """Carrier frequency (Hz, as the camera sees it) of symbol index k; 0 for constant light."""
        return np.zeros(np.shape(k), dtype=np.float64)

    def packet_position(self, k):
        """Position of symbol index k within its packet; -1 where not modulated."""
        return np.full(np.shape(k), -1, dtype=np.int64)

    def describe(self) -> dict:
        return {"kind": self.kind}


class Constant(Waveform):
    """Unmodulated illumination LED, always on (``level`` scales its brightness)."""

    kind = "constant"

    def __init__(self, level: float = 1.0):
        self.level = float(level)

    def exposure_on_time(self, t_start, exposure_s):
        return np.full(np.shape(t_start), self.level * float(exposure_s))

    def state(self, t):
        return np.full(np.shape(t), self.level)

    def describe(self) -> dict:
        return {"kind": self.kind, "level": self.level}


class Tone(Waveform):
    """Luxapose-style beacon: a constant-frequency square wave (nominal ``f_hz`` in LED time)."""

    kind = "tone"

    def __init__(self, f_hz: float, clock: Clock = Clock(), phase_cycles: float = 0.0):
        if not f_hz > 0:
            raise ValueError(f"tone frequency must be positive, got {f_hz}")
        self.f_hz = float(f_hz)
        self.clock = clock
        self.phase_cycles = float(phase_cycles)

    @property
    def f_camera_hz(self) -> float:
        return self.f_hz * (1.0 + self.clock.offset)

    def exposure_on_time(self, t_start, exposure_s):
        ta = self.clock.led_time(t_start)
        tb = self.clock.led_time(np.asarray(t_start, dtype=np.float64) + exposure_s)
        pa = self.phase_cycles + self.f_hz * ta
        pb = self.phase_cycles + self.f_hz * tb
        return (on_phase(pb) - on_phase(pa)) / self.f_hz / (1.0 + self.clock.offset)

    def frequency_of_index(self, k):
        return np.full(np.shape(k), self.f_camera_hz)

    def state(self, t):
        phi = self.phase_cycles + self.f_hz * self.clock.led_time(t)
        return (phi - np.floor(phi) < 0.5).astype(np.float64)

    def describe(self) -> dict:
        return {
            "kind": self.kind,
            "tone_hz": self.f_hz,
            "tone_camera_hz": self.f_camera_hz,
            "clock_offset": self.clock.offset,
            "clock_t0_s": self.clock.t0_s,
            "phase_cycles": self.phase_cycles,
        }


class FSOOK(Waveform):
    """2FSOOK: the LED's packet repeated back to back, one sampling symbol per symbol period.

    Symbol index ``k`` covers LED time [k/R, (k+1)/R) and sends ``packet[(k + packet_phase) % P]``
    on subcarrier f0 (symbol 0) or f1 (symbol 1). The carrier phase is continuous across symbols.
    """

    kind = "2fsook"

    def __init__(
        self,
        led_id: int,
        code: LineCode = LineCode(),
        clock: Clock = Clock(),
        packet_phase: int = 0,
        phase_cycles: float = 0.0,
        packet=None,
    ):
        self.led_id = int(led_id)
        self.code = code  # anything with f0_hz, f1_hz, symbol_rate_hz (a LineCode, a binary scheme)
        self.clock = clock
        # the packet: 2FSOOK's line code, or the given symbols (another binary scheme's packet)
        self.packet = (encode_packet(led_id, code) if packet is None else np.asarray(packet)).astype(np.int64)
        self.kind = getattr(code, "name", "2fsook")
        P = len(self.packet)
        self.packet_phase = int(packet_phase) % P
        self.phase_cycles = float(phase_cycles)
        self.rate = float(code.symbol_rate_hz)
        # symbol j of each period (k = q P + j) and the cycles it spans
        self._sym = self.packet[(np.arange(P) + self.packet_phase) % P]
        self._freq = np.where(self._sym == 1, code.f1_hz, code.f0_hz).astype(np.float64)
        cycles = self._freq / self.rate
        self._cyc_start = np.concatenate([[0.0], np.cumsum(cycles)[:-1]])
        self._cyc_period = float(cycles.sum())

    def _split(self, k):
        k = np.asarray(k, dtype=np.int64)
        P = len(self.packet)
        return np.floor_divide(k, P), np.mod(k, P)

    def _phase_at(self, tau, k):
        """Carrier phase (cycles) at LED time tau, known to lie in symbol k."""
        q, j = self._split(k)
        start = self.phase_cycles + q * self._cyc_period + self._cyc_start[j]
        return start + self._freq[j] * (tau - k / self.rate)

    def _symbol_index_led(self, tau):
        return np.floor(np.asarray(tau) * self.rate).astype(np.int64)

    def symbol_index(self, t):
        return self._symbol_index_led(self.clock.led_time(t))

    def state(self, t):
        tau = self.clock.led_time(t)
        phi = self._phase_at(tau, self._symbol_index_led(tau))
        return (phi - np.floor(phi) < 0.5).astype(np.float64)

    def symbol_value(self, k):
        return self._sym[self._split(k)[1]]

    def packet_position(self, k):
        return (self._split(k)[1] + self.packet_phase) % len(self.packet)

    def frequency_of_index(self, k):
        return self._freq[self._split(k)[1]] * (1.0 + self.clock.offset)

    def exposure_on_time(self, t_start, exposure_s):
        ta = np.atleast_1d(self.clock.led_time(t_start))
        tb = np.atleast_1d(self.clock.led_time(np.asarray(t_start, dtype=np.float64) + exposure_s))
        ka = self._symbol_index_led(ta)
        kb = self._symbol_index_led(tb)
        n_pieces = int((kb - ka).max()) + 1 if ka.size else 1
        total = np.zeros_like(ta)
        for m in range(n_pieces):  # pieces of the window in consecutive symbols (1 or 2 usually)
            k = ka + m
            lo = np.maximum(ta, k / self.rate)
            hi = np.minimum(tb, (k + 1) / self.rate)
            valid = (k <= kb) & (hi > lo)
            j = self._split(k)[1]
            g = (on_phase(self._phase_at(hi, k)) - on_phase(self._phase_at(lo, k))) / self._freq[j]
            total += np.where(valid, g, 0.0)
        out = total / (1.0 + self.clock.offset)
        return out.reshape(np.shape(t_start))

    def describe(self) -> dict:
        return {
            "kind": self.kind,
            "led_id": self.led_id,
            "clock_offset": self.clock.offset,
            "clock_t0_s": self.clock.t0_s,
            "packet_phase": self.packet_phase,
            "phase_cycles": self.phase_cycles,
        }


def random_clock(rng: np.random.Generator, max_offset: float, rate_hz: float) -> Clock:
    """Clock with a uniform offset in [-max_offset, max_offset] and a uniform symbol phase."""
    offset = float(rng.uniform(-max_offset, max_offset)) if max_offset > 0 else 0.0
    t0 = -float(rng.uniform(0.0, 1.0)) / rate_hz
    return Clock(offset=offset, t0_s=t0)

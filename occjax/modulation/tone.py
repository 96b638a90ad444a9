"""Tone beacons (Luxapose): each LED sends one constant square-wave frequency, its ID.

The decoder's model (log-frequency likelihood with the oscillators' drift, the 4-sigma gate) is
:mod:`occjax.decode.tone`; per-frame IDs come from the frame's joint assignment."""

from __future__ import annotations

import math

import numpy as np

from . import ModulationScheme, track_fields

# periods of its frequency a region's band record needs for a tone ID (scripts/decode_halo_study.py:
# confidently wrong tones on cores of <= 1.0 periods of 2 kHz, none from 1.18)
MIN_PERIODS = 1.2


class ToneScheme(ModulationScheme):
    name = "tone"
    frame_min_confidence = 0.99

    def __init__(self, tones: dict[int, float], drift: float = 0.01, tolerance: float | None = 0.05):
        self.tones = {int(k): float(v) for k, v in tones.items()}
        self.drift = float(drift)
        self.tolerance = tolerance

    @classmethod
    def from_meta(cls, mod, leds, fail):
        tones = {}
        for k, led in enumerate(leds):
            f = led.get("tone_hz")
            if f is None:
                fail(f"leds[{k}].tone_hz", "required for scheme 'tone'")
            tones[int(led["id"])] = float(f)
        drift = mod.get("drift", 0.01)
        if isinstance(drift, bool) or not isinstance(drift, int | float) or not 0 < drift < 0.5:
            fail("modulation.drift", f"expected the oscillators' relative drift in (0, 0.5), got {drift!r}")
        return cls(tones, float(drift))

    def meta(self):
        return {"scheme": self.name} if self.drift == 0.01 else {"scheme": self.name, "drift": self.drift}

    def led_meta(self, led_id):
        return {"tone_hz": self.tones[int(led_id)]}

    def waveform(self, led_id, clock, rng):
        from occjax.sim.waveform import Tone

        return Tone(self.tones[int(led_id)], clock, float(rng.uniform()))

    @property
    def frequencies_hz(self):
        return tuple(sorted(set(self.tones.values())))

    def track_evidence(self, obs, ids, *, fps, row_time_s, eps_max):
        from occjax.decode.tone import tone_loglik, tone_track

        r = tone_track(obs["f"], self.tones, sigmas_hz=obs["fs"], tolerance=self.tolerance, drift=self.drift)
        entry = track_fields(r)
        entry.update(freq_hz=r.freq_hz, sigma_hz=r.sigma_hz)
        periods = float(np.median(obs["lines"])) * r.freq_hz * row_time_s if obs.get("lines") else math.inf
        entry["periods"] = periods
        if periods < MIN_PERIODS:
            # a partial cycle fits a range of frequencies with a small formal sigma: no ID
            # (glare renders, cores of 0.7-1.0 periods: 16 of 60 LEDs got a wrong tone at >= 0.99)
            entry.update(id=None, status="insufficient")
        elif math.isfinite(r.freq_hz):
            F = np.array([self.tones[i] for i in ids])
            ll, ll_none = tone_loglik([r.freq_hz], [r.sigma_hz / r.freq_hz], F, drift=self.drift)
            if self.tolerance is not None:  # (a hard cap on the relative distance)
                ll[0, np.abs(r.freq_hz / F - 1) > self.tolerance] = -np.inf
            entry["_evidence"] = (ll[0], float(ll_none[0]))
        return entry

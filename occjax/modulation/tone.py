"""Tone beacons (Luxapose): each LED sends one constant square-wave frequency, its ID.

The decoder's model (each tone's likelihood from the band profiles' fits at its frequency over
the oscillators' drift, tempered by the misfit's correlation along the lines; the 4-sigma gate) is
:mod:`occjax.decode.tone`; per-frame IDs come from the frame's joint assignment."""

from __future__ import annotations

import math

import numpy as np

from . import ModulationScheme, track_fields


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
        from occjax.decode.tone import MIN_PERIODS, combine_frequencies, decision, track_loglik

        freq, s_rel = combine_frequencies(obs["f"], obs["fs"])
        entry = {"freq_hz": freq, "sigma_hz": s_rel * freq}
        lines = float(np.median(obs["lines"])) if obs.get("lines") else math.inf
        if obs.get("lines"):
            entry["periods"] = lines * freq * row_time_s
        # the lines that measure the modulation (a blurred disc's rim lines do not: frame._tone_lines)
        clean = float(np.median([t[3] for t in obs["tone"]])) if obs.get("tone") else lines
        short = min(lines, clean) * min(self.frequencies_hz) * row_time_s < MIN_PERIODS
        if not obs.get("tone") or not math.isfinite(freq):
            r = decision(None, None, ids)
        else:
            # the band profiles' likelihoods (occjax.decode.tone.band_loglik) are over the scheme's
            # distinct frequencies, in the order of frequencies_hz
            ll_grid, ll_peak, sigma, _ = (np.array(a) for a in zip(*obs["tone"], strict=True))
            nus = np.asarray(self.frequencies_hz) * row_time_s
            nu_pk = np.asarray(obs["f"], np.float64) * row_time_s
            detune = (nu_pk[:, None] / nus[None, :] - 1.0) / self.drift
            cap = None if self.tolerance is None else self.tolerance / self.drift
            ll_f, ll_none = track_loglik(
                ll_grid, ll_peak, detune, sigma[:, None] / (nus[None, :] * self.drift), max_detune=cap
            )
            col = {f: j for j, f in enumerate(self.frequencies_hz)}
            ll = np.array([ll_f[col[self.tones[i]]] for i in ids])
            r = decision(None, None, ids) if short else decision(ll, ll_none, ids)
            entry["_evidence"] = (ll, ll_none)
            if short:  # (in the frame's assignment as the LED it may be, never given an ID)
                entry["_no_id"] = True
        entry.update(track_fields(r))
        return entry

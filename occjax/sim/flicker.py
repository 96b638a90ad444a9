"""Whole-sensor flicker frames: the standard read-out-time capture, rendered with exact exposure integrals.

The procedure of gyroflow's ``rollingshutter`` tool and OpenDroneMap's RSCalibration guide: an LED
blinking at a known frequency lights the whole sensor through a diffuser (white paper over the
lens, or the lens removed), the exposure is short, and each read-out line records the fraction
of its exposure window during which the LED was on, so the frame shows bands across the readout
direction with period ``1 / (f row_time)`` lines.

Model (per pixel, electrons, before the sensor of :mod:`occjax.sim.sensor`)::

    e(x, y) = flux_e_per_s * V(x, y) * [on_time(line) + ambient * exposure_s] + dark

- ``line`` is the row (``readout_axis="rows"``) or the column (``"cols"``); line ``l`` exposes
  over ``[t_frame + l * row_time_s, + exposure_s]``.
- ``on_time`` is the exact integral of the LED's square wave of duty ``d`` over that window
  (closed form below, no point sampling); several LEDs either light separate zones of the sensor
  (``zones``: a tone per band of columns, e.g. two LEDs behind one diffuser split by a card) or
  add on every pixel (``mix``).
- ``V`` is the vignetting of a diffuser seen through a lens: the cos^4 law of the off-axis angle,
  ``V = (1 + r^2 / f_px^2)^-2`` (``r`` the distance from the image centre, ``vignetting_f_px``; None
  = flat), times a slow linear tilt across the frame (an unevenly lit diffuser).
- ``ambient``: unmodulated light, as a fraction of the LED's full-on level.
- LED time runs ``(1 + clock_offset)`` fast against the camera (its crystal's error).

The square wave of duty ``d`` is on while ``frac(phi) < d`` (``phi = phase + f tau`` in cycles);
its cumulative on-phase is ``G(phi) = d floor(phi) + min(frac(phi), d)``, so the on-time between
camera times ``ta`` and ``tb`` is ``(G(phi(tb)) - G(phi(ta))) / (f (1 + offset))``.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from occjax.sim.sensor import SensorModel


@dataclasses.dataclass(frozen=True)
class FlickerTone:
    """One LED: nominal frequency (Hz, LED clock), duty cycle, phase (cycles), relative flux."""

    freq_hz: float
    duty: float = 0.5
    phase_cycles: float = 0.0
    flux: float = 1.0
    clock_offset: float = 0.0  # fractional frequency error of the LED clock against the camera

    @property
    def camera_hz(self) -> float:
        return self.freq_hz * (1.0 + self.clock_offset)


def cumulative_on_phase(phi, duty: float):
    """G(phi) = duty * floor(phi) + min(frac(phi), duty): on-cycles of a duty-``duty`` square wave."""
    phi = np.asarray(phi, np.float64)
    fl = np.floor(phi)
    return duty * fl + np.minimum(phi - fl, duty)


def on_time(tone: FlickerTone, t_start, exposure_s: float):
    """Exact on-time (s) of ``tone`` within ``[t_start, t_start + exposure_s]`` (camera clock). (N,) -> (N,)."""
    t_start = np.asarray(t_start, np.float64)
    f = tone.camera_hz
    pa = tone.phase_cycles + f * t_start
    pb = tone.phase_cycles + f * (t_start + exposure_s)
    return (cumulative_on_phase(pb, tone.duty) - cumulative_on_phase(pa, tone.duty)) / f


@dataclasses.dataclass(frozen=True)
class FlickerCapture:
    """A camera looking at a diffuser lit by blinking LEDs. Sizes in px, times in s.

    zones: False = every tone lights the whole sensor (superposed); True = one tone per zone, the
    zones splitting the image into equal bands of columns (``readout_axis="rows"``) or rows
    (``"cols"``), i.e. across the readout direction, so each zone holds every line.
    """

    width: int = 1920
    height: int = 1080
    row_time_s: float = 20e-6
    exposure_s: float = 1 / 8000
    readout_axis: str = "rows"
    tones: tuple[FlickerTone, ...] = (FlickerTone(1000.0),)
    zones: bool = False
    flux_e_per_s: float = 3.0e7  # full-on electrons per second at the image centre
    ambient: float = 0.02
    vignetting_f_px: float | None = 1500.0
    tilt: float = 0.1  # relative illumination change from one side of the frame to the other
    sensor: SensorModel = SensorModel(gain_dn_per_e=0.04, read_noise_e=3.0, full_well_e=6000.0, black_level_dn=2.0)

    def __post_init__(self):
        if self.readout_axis not in ("rows", "cols"):
            raise ValueError(f"readout_axis must be 'rows' or 'cols', got {self.readout_axis!r}")
        if not (self.row_time_s > 0 and self.exposure_s > 0):
            raise ValueError("row_time_s and exposure_s must be positive")
        if not self.tones:
            raise ValueError("give at least one tone")

    @property
    def n_lines(self) -> int:
        return self.height if self.readout_axis == "rows" else self.width

    def nu(self, k: int = 0) -> float:
        """True band frequency of tone k, cycles per line."""
        return self.tones[k].camera_hz * self.row_time_s

    def vignetting(self) -> np.ndarray:
        """(H, W) relative illumination, 1 at the centre."""
        h, w = self.height, self.width
        v, u = np.mgrid[0:h, 0:w].astype(np.float64)
        u -= (w - 1) / 2
        v -= (h - 1) / 2
        out = 1.0 + self.tilt * u / max(w - 1, 1)
        if self.vignetting_f_px:
            out = out * (1.0 + (u * u + v * v) / self.vignetting_f_px**2) ** -2
        return out

    def electrons(self, t_frame: float = 0.0) -> np.ndarray:
        """Noise-free mean electrons (H, W) of the frame whose line 0 starts exposing at t_frame."""
        t = t_frame + np.arange(self.n_lines) * self.row_time_s
        per_line = np.stack([on_time(tn, t, self.exposure_s) * tn.flux for tn in self.tones])  # (n_tones, L)
        if self.readout_axis == "rows":
            lines = per_line[:, :, None] * np.ones((1, 1, self.width))
        else:
            lines = per_line[:, None, :] * np.ones((1, self.height, 1))
        if self.zones and len(self.tones) > 1:
            across = self.width if self.readout_axis == "rows" else self.height
            zone = np.minimum(np.arange(across) * len(self.tones) // across, len(self.tones) - 1)
            sel = zone[None, :] if self.readout_axis == "rows" else zone[:, None]
            lit = np.take_along_axis(lines, np.broadcast_to(sel, lines.shape[1:])[None], axis=0)[0]
        else:
            lit = lines.sum(axis=0)
        return self.flux_e_per_s * self.vignetting() * (lit + self.ambient * self.exposure_s)

    def render(self, rng: np.random.Generator | None, t_frame: float = 0.0, noise: bool = True) -> np.ndarray:
        """One uint8 frame (H, W) through the sensor (shot/read noise, gain, black level, gamma, JPEG)."""
        return self.sensor.digitise(self.electrons(t_frame), self.exposure_s, rng, noise=noise)

    def frames(self, n: int, seed: int = 0, fps: float = 30.0):
        """n frames of a video at ``fps`` (the LED phase drifts between frames as it would)."""
        rng = np.random.default_rng(seed)
        return [self.render(rng, t_frame=k / fps) for k in range(n)]

    def meta(self, fps: float = 30.0, row_time_in_meta: bool = True) -> dict:
        """meta.json of a recording of this capture: a tone recording whose LED map holds the tones
        (positions are placeholders: a diffuser capture locates nothing); the true row time is in
        ``simulation`` and, with ``row_time_in_meta``, in ``camera`` too."""
        cam = {"width": self.width, "height": self.height, "exposure_s": self.exposure_s}
        if row_time_in_meta:
            cam["row_time_s"] = self.row_time_s
        return {
            "format": "occjax-recording/1",
            "camera": cam,
            "readout_axis": self.readout_axis,
            "fps": fps,
            "modulation": {"scheme": "tone"},
            "leds": [
                {"id": k + 1, "position_m": [0.0, 0.0, 0.0], "tone_hz": tn.freq_hz} for k, tn in enumerate(self.tones)
            ],
            "simulation": {
                "kind": "whole-sensor flicker (occjax.sim.flicker)",
                "row_time_s": self.row_time_s,
                "tones_camera_hz": [tn.camera_hz for tn in self.tones],
                "zones": self.zones,
            },
        }

    def write(self, path, n: int, seed: int = 0, fps: float = 30.0, row_time_in_meta: bool = True):
        """Write an occjax recording of n frames (PNG; the sensor's JPEG, if any, is already applied)."""
        from occjax.io import write_recording

        return write_recording(path, self.meta(fps, row_time_in_meta), self.frames(n, seed, fps))

"""A realised scenario: scene, trajectory, IMU and a streaming frame generator, plus the recording
metadata and truth tables. Deterministic per seed: every frame draws its noise from its own
``SeedSequence([seed, 3, frame])``, so frames can be rendered in any order or in parallel."""

from __future__ import annotations

import csv
import io
from collections.abc import Iterator

import numpy as np

from occjax.sim.render import TRUTH_LED_COLUMNS, led_truth, render_electrons, render_frame
from occjax.sim.scenarios import Scenario, get_scenario


def _rng(seed: int, *stream: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed), *stream]))


def _fmt(v):
    if isinstance(v, str):
        return v
    if isinstance(v, (int, np.integer)) and not isinstance(v, bool):
        return str(int(v))
    return repr(float(v))


def _reflection_of(led) -> dict:
    return {"reflection_of": led.reflection_of} if led.reflection_of >= 0 else {}


class Simulation:
    """scenario: a :class:`Scenario` or its name. n_frames: default the scenario's.

    jpeg_in_render: apply the scenario's JPEG compression inside :meth:`frame` (set False when the
    writer stores JPEG files itself, so frames are compressed once).
    """

    def __init__(
        self,
        scenario: Scenario | str,
        n_frames: int | None = None,
        seed: int = 0,
        jpeg_quality: int | None = None,
        jpeg_in_render: bool = True,
        supersample: int = 4,
    ):
        import dataclasses

        self.scenario = get_scenario(scenario) if isinstance(scenario, str) else scenario
        self.seed = int(seed)
        self.n_frames = int(self.scenario.default_frames if n_frames is None else n_frames)
        if self.n_frames < 1:
            raise ValueError(f"n_frames must be >= 1, got {self.n_frames}")
        self.jpeg_quality = self.scenario.jpeg_quality if jpeg_quality is None else int(jpeg_quality)
        self.camera = self.scenario.camera
        self.sensor = dataclasses.replace(
            self.scenario.sensor, jpeg_quality=self.jpeg_quality if jpeg_in_render else None
        )
        self.supersample = supersample
        self.scene = self.scenario.scene(_rng(seed, 0))
        self.trajectory = self.scenario.trajectory(self.n_frames, self.camera.fps, _rng(seed, 1))
        self.imu, self.imu_bias = self.scenario.imu.readings(self.trajectory, self.camera.fps, _rng(seed, 2))
        jitter = self.scenario.frame_jitter_s
        self.t_frames = np.arange(self.n_frames) / self.camera.fps
        if jitter > 0:
            self.t_frames = self.t_frames + _rng(seed, 4).normal(0.0, jitter, self.n_frames)
        self.imu["t_s"] = self.t_frames.copy()

    def t_frame(self, i: int) -> float:
        """Camera time (s) at which line 0 of frame i starts exposing (i / fps plus any jitter)."""
        return float(self.t_frames[i])

    def pose_arg(self, i: int):
        """What the renderer gets for frame i: the frame's Pose, or t -> Pose when the camera moves
        during readout."""
        if self.scenario.motion_during_readout:
            traj, fps = self.trajectory, self.camera.fps
            return lambda t: traj.pose_at(t, fps)
        return self.trajectory.pose(i)

    def frame(self, i: int, with_truth: bool = True):
        """(image uint8 (H, W), truth rows or None) of frame i."""
        pose = self.pose_arg(i)
        rng = _rng(self.seed, 3, i)
        if with_truth:
            return render_frame(
                self.scene, self.camera, pose, self.t_frame(i), rng, self.sensor, frame=i, supersample=self.supersample
            )
        e, _ = render_electrons(self.scene, self.camera, pose, self.t_frame(i), self.supersample, self.sensor)
        bg = self.scene.ambient_e_per_s * self.camera.exposure_s
        return self.sensor.digitise(e, self.camera.exposure_s, rng, background_e=bg), None

    def frames(self) -> Iterator[np.ndarray]:
        """Stream all frames (never held in memory together)."""
        for i in range(self.n_frames):
            yield self.frame(i, with_truth=False)[0]

    def led_truth_rows(self) -> Iterator[dict]:
        """truth_leds.csv rows for every frame and LED (geometry and waveform only, no pixels)."""
        for i in range(self.n_frames):
            pose = self.pose_arg(i)
            for led in self.scene.leds:
                yield led_truth(led, self.camera, pose, self.t_frame(i), i)

    def truth_leds_csv(self) -> str:
        buf = io.StringIO()
        w = csv.DictWriter(buf, TRUTH_LED_COLUMNS, lineterminator="\n")
        w.writeheader()
        for row in self.led_truth_rows():
            w.writerow({k: _fmt(v) for k, v in row.items()})
        return buf.getvalue()

    def truth(self) -> dict:
        t = self.trajectory
        return {
            "frame": np.arange(self.n_frames),
            "x_m": t.position_m[:, 0],
            "y_m": t.position_m[:, 1],
            "z_m": t.position_m[:, 2],
            "roll_rad": t.roll,
            "pitch_rad": t.pitch,
            "yaw_rad": t.yaw,
            "t_s": np.arange(self.n_frames) / self.camera.fps,
        }

    def meta(self) -> dict:
        sc, cam = self.scenario, self.camera
        scheme = sc.modulation()
        mod = scheme.meta()
        leds, illum, reflections = [], [], []
        for led in self.scene.leds:
            if led.kind == "illumination":
                d = {"index": led.index, "position_m": led.position_m.tolist(), "diameter_m": led.diameter_m}
                if led.rect_m is not None:
                    d.update(rect_m=list(led.rect_m), normal=led.normal.tolist())
                illum.append(d)
                continue
            if led.kind == "reflection":  # not a map LED: a virtual image of one
                reflections.append(
                    {"index": led.index, "reflection_of": led.reflection_of, "id": led.led_id,
                     "position_m": led.position_m.tolist(), "mirror": led.mirror.describe()}
                )  # fmt: skip
                continue
            d = {"id": led.led_id, "position_m": led.position_m.tolist(), "diameter_m": led.diameter_m}
            d.update(scheme.led_meta(led.led_id))
            leds.append(d)
        sensor = {
            k: getattr(self.sensor, k)
            for k in ("gain_dn_per_e", "read_noise_e", "full_well_e", "black_level_dn", "dark_current_e_per_s")
        }
        optional = {}  # the new optics, only when used (older scenarios' meta.json stay as they were)
        if self.sensor.tone_curve != "gamma":
            sensor["tone_curve"] = self.sensor.tone_curve
        if self.sensor.black_point_e > 0:
            sensor["black_point_e"] = self.sensor.black_point_e
        if self.sensor.cfa is not None:
            sensor.update(cfa=self.sensor.cfa, cfa_white=list(self.sensor.cfa_white))
        if cam.glare is not None:
            optional["glare"] = cam.glare.describe()
        profiles = {str(led.index): led.profile.describe() for led in self.scene.leds if led.profile is not None}
        if profiles:
            optional["emission_profiles"] = profiles
        if reflections:
            optional["reflections"] = reflections
        return {
            "camera": cam.meta(),
            "row_time_s": cam.row_time_s,
            "readout_axis": cam.readout_axis,
            "exposure_s": cam.exposure_s,
            "fps": cam.fps,
            "modulation": mod,
            "leds": leds,
            "simulation": {
                "generator": "occjax.sim",
                "scenario": sc.name,
                "description": sc.description,
                "seed": self.seed,
                "n_frames": self.n_frames,
                "frame_time_s": "t_frame(i) = i / fps (+ jitter): camera time at which line 0 of frame i starts "
                "exposing; truth_leds.csv t_frame_s and imu.csv t_s hold it",
                "truth_pose_time": "truth.csv: pose at the nominal frame time i / fps (its t_s column)",
                "frame_jitter_s": sc.frame_jitter_s,
                "motion_during_readout": sc.motion_during_readout,
                "psf_sigma_px": cam.psf_sigma_px,
                "jpeg_quality": self.jpeg_quality,
                "sensor": sensor,
                "led_on_dn": sc.led_on_dn,
                "ambient_dn": sc.ambient_dn,
                "lambertian_m": sc.lambertian_m,
                "clock_max_offset": sc.clock_max_offset,
                "led_waveforms": [
                    dict(index=led.index, **led.waveform.describe(), **_reflection_of(led)) for led in self.scene.leds
                ],
                "illumination_leds": illum,
                **optional,
                "imu_bias_rad": self.imu_bias,
                "imu_noise_rad": {"roll_pitch": sc.imu.noise_rad, "yaw": sc.imu.yaw_noise_rad},
                "truth_leds": "truth_leds.csv",
            },
        }

    def write(self, out, frame_format: str | None = None, overwrite: bool = False, progress: bool = False):
        """Write the recording with :func:`occjax.io.write_recording`; returns its path."""
        from occjax.io import write_recording

        fmt = frame_format or ("jpg" if self.jpeg_quality is not None else "png")
        frames = self.frames()
        if progress:
            from tqdm import tqdm

            frames = tqdm(frames, total=self.n_frames, unit="frame", leave=False, disable=None)
        return write_recording(
            out,
            self.meta(),
            frames,
            frame_format=fmt,
            jpeg_quality=self.jpeg_quality or 95,
            imu=self.imu,
            truth=self.truth(),
            extra_files={"truth_leds.csv": self.truth_leds_csv()},
            overwrite=overwrite,
        )

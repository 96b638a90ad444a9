"""Physically based rolling-shutter camera simulator for 2FSOOK / tone LED beacons.

Modules: :mod:`~occjax.sim.waveform` (continuous-time LED drive, exact exposure integrals),
:mod:`~occjax.sim.optics` (camera model, back-projected LED discs, Lambertian radiometry),
:mod:`~occjax.sim.sensor` (noise, gain, quantisation, JPEG), :mod:`~occjax.sim.trajectory`
(poses and IMU), :mod:`~occjax.sim.render` (frames and per-LED truth),
:mod:`~occjax.sim.scenarios` (named set-ups) and :mod:`~occjax.sim.simulation` (recordings).
See docs/simulator.md.
"""

from occjax.sim.optics import LED, CameraModel, Pose, attitude_R_wc, led_geometry, project_points
from occjax.sim.render import TRUTH_LED_COLUMNS, Scene, led_truth, render_electrons, render_frame
from occjax.sim.scenarios import SCENARIOS, LedSpec, Scenario, get_scenario, row_time_for
from occjax.sim.sensor import SensorModel
from occjax.sim.simulation import Simulation
from occjax.sim.trajectory import ImuModel, Trajectory
from occjax.sim.waveform import FSOOK, Clock, Constant, Tone

__all__ = [
    "LED", "CameraModel", "Clock", "Constant", "FSOOK", "ImuModel", "LedSpec", "Pose", "SCENARIOS", "Scenario",
    "Scene", "SensorModel", "Simulation", "TRUTH_LED_COLUMNS", "Tone", "Trajectory", "attitude_R_wc", "get_scenario",
    "led_geometry", "led_truth", "project_points", "render_electrons", "render_frame", "row_time_for",
]  # fmt: skip

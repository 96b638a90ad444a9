"""Recordings for the recording-level model study (docs/recording-model.md): renders the scenarios
once and caches their decode, so the study can vary the IMU (bias, noise) and the solver without
re-rendering or re-decoding.

    python scripts/recording_model_data.py --out /tmp/recmodel-data [--only NAME ...]

Each recording goes to OUT/NAME (an occjax recording) with OUT/NAME/decoded.json (the
DecodeResult of ``occjax.decode.decode_recording``). Existing ones are kept.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

DEG = np.pi / 180


def walk_1mps():
    """paper-walk at 1 m/s rms walking speed and a 30 ms read-out (600 rows x 50 us)."""
    from occjax.sim import trajectory as T
    from occjax.sim.scenarios import CEILING_Z, HAND_Z, get_scenario

    s = get_scenario("paper-walk")
    cam = dataclasses.replace(s.camera, row_time_s=50e-6)
    del CEILING_Z
    return dataclasses.replace(
        s,
        name="paper-walk-1mps",
        description="paper-walk at 1 m/s rms, 30 ms read-out (600 rows x 50 us)",
        camera=cam,
        trajectory=lambda n, fps, rng: T.walk(n, fps, ((-0.8, 0.8), (-0.8, 0.8)), HAND_Z, 1.0, 3 * DEG, rng),
    )


def independent():
    """Another camera: 1280x720, f = 1100 px, 12 us/row read-out along rows, 30 fps, JPEG q=92,
    barrel distortion, 5 OCC LEDs 2.2 m above, slow hand-held sway."""
    from occjax.protocol import LineCode
    from occjax.sim import trajectory as T
    from occjax.sim.optics import CameraModel
    from occjax.sim.scenarios import LedSpec, Scenario, _occ_ids
    from occjax.sim.sensor import SensorModel

    cam = CameraModel(width=1280, height=720, fx=1100.0, fy=1100.0, cx=641.3, cy=357.8, row_time_s=20e-6,
                      exposure_s=1 / 6000, fps=30.0, psf_sigma_px=0.9)  # fmt: skip
    ids = _occ_ids(5)
    xy = ((-0.6, -0.3), (0.55, -0.35), (-0.5, 0.4), (0.6, 0.3), (0.05, 0.0))
    leds = tuple(LedSpec("occ", (x, y, 3.2), i, 0.2) for (x, y), i in zip(xy, ids, strict=True))
    return Scenario(
        "independent-720p",
        "1280x720 camera, f 1100 px, 20 us/row, 30 fps, JPEG q=92, 5 OCC LEDs 2.2 m above, hand-held sway",
        cam,
        SensorModel(read_noise_e=3.0, gamma=2.2),
        leds,
        lambda n, fps, rng: T.static(n, (0.1, 0.05, 1.0), 4 * DEG, -3 * DEG, 0.7, tremor_rad=0.5 * DEG, rng=rng),
        code=LineCode(symbol_rate_hz=30.0),
        default_frames=60,
        jpeg_quality=92,
    )


def recordings():
    """name -> (scenario or name, n_frames, scale)."""
    return {
        "paper-table3": ("paper-table3", 150, None),
        "paper-walk": ("paper-walk", 200, None),
        "paper-walk-1mps": (walk_1mps(), 200, None),
        "calibration": ("calibration", 300, None),
        "phone-1080p": ("phone-1080p", 60, None),
        "phone-photo-tone": ("phone-photo-tone", 12, 0.25),
        "phone-photo-2fsook": ("phone-photo-2fsook", 24, 0.25),
        "independent-720p": (independent(), 60, None),
    }


def make(out: Path, name: str, spec, seed: int = 7) -> Path:
    from occjax.decode import decode_recording
    from occjax.io import read_recording
    from occjax.sim.scenarios import get_scenario
    from occjax.sim.simulation import Simulation

    scenario, n, scale = spec
    path = out / name
    if not (path / "meta.json").exists():
        sc = get_scenario(scenario, scale) if isinstance(scenario, str) else scenario
        t0 = time.perf_counter()
        Simulation(sc, n_frames=n, seed=seed).write(path)
        print(f"{name}: rendered {n} frames in {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    dec_path = path / "decoded.json"
    if not dec_path.exists():
        t0 = time.perf_counter()
        dec = decode_recording(read_recording(path))
        dec_path.write_text(dec.to_json())
        print(f"{name}: decoded in {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    return path


def load_decoded(path: Path):
    from occjax.decode import DecodeResult

    d = json.loads((Path(path) / "decoded.json").read_text())
    return DecodeResult(d["frames"], d["tracks"], d["warnings"], d["skipped"], d["info"])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--only", nargs="*", default=None)
    a = ap.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    for name, spec in recordings().items():
        if a.only and name not in a.only:
            continue
        make(a.out, name, spec)


if __name__ == "__main__":
    main()

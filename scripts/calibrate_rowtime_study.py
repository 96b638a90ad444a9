"""Row-time calibration on simulated captures (occjax.sim): error vs truth and sigma honesty.

For several cameras (row time, LED frequency) and seeds, render a short static capture of one
LED blinking at a known frequency (tone scenario, crystal clock +-0.1 %), run
``calibrate_row_time`` on the frames (never on truth) and compare with the simulator's row time.

    python scripts/calibrate_rowtime_study.py [--trials 10] [--out benchmarks/results/calibrate_rowtime_study.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np

import occjax  # noqa: F401
from occjax.calibrate.rowtime import calibrate_row_time
from occjax.sim import scenarios as S
from occjax.sim import trajectory as T
from occjax.sim.simulation import Simulation

CASES = [(41.67e-6, 2000.0), (20e-6, 3000.0), (10e-6, 5000.0)]


def scenario(row_time_s, hz):
    base = S.tone()
    cam = dataclasses.replace(base.camera, row_time_s=row_time_s)
    return dataclasses.replace(
        base,
        name="rowtime",
        camera=cam,
        leds=(S.LedSpec("tone", (0.0, 0.0, S.CEILING_Z), 1, tone_hz=hz),),
        trajectory=lambda n, fps, rng: T.calibration(n, 4, (0.0, 0.0, S.HAND_Z), (0.2, 0.2, 0.3), np.radians(10), rng),
    )


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--frames", type=int, default=12)
    ap.add_argument("--out", default="benchmarks/results/calibrate_rowtime_study.json")
    a = ap.parse_args()
    rows = []
    for rt, hz in CASES:
        rel, z, zc = [], [], []
        for seed in range(a.trials):
            sim = Simulation(scenario(rt, hz), a.frames, seed, jpeg_in_render=False)
            r = calibrate_row_time(sim.frames(), hz)
            truth = sim.camera.row_time_s
            rel.append(r.row_time_s / truth - 1)
            z.append((r.row_time_s - truth) / r.sigma_row_time_s)
            # the LED clock is off by U(+-0.1 %) (scenario clock_max_offset): its sigma, 0.1 %/sqrt(3)
            s_tot = np.hypot(r.sigma_row_time_s, 1e-3 / np.sqrt(3) * r.row_time_s)
            zc.append((r.row_time_s - truth) / s_tot)
        rel, z, zc = np.array(rel), np.abs(np.array(z)), np.abs(np.array(zc))
        row = dict(
            row_time_s=rt,
            known_hz=hz,
            trials=a.trials,
            frames=a.frames,
            max_abs_rel_err=float(np.abs(rel).max()),
            rms_rel_err=float(np.sqrt(np.mean(rel**2))),
            within_1sigma=float(np.mean(z <= 1)),
            within_3sigma=float(np.mean(z <= 3)),
            within_1sigma_with_led_clock_sigma=float(np.mean(zc <= 1)),
            within_3sigma_with_led_clock_sigma=float(np.mean(zc <= 3)),
        )
        rows.append(row)
        print(json.dumps(row))
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()

"""Simulator speed: ms per frame for every scenario, the bounding-box renderer against a
full-frame baseline (every pixel supersampled for every LED), and the cost of the phone scenarios'
veiling glare (the same scenario without it), all in the same run.

    python benchmarks/sim_render_speed.py [--frames N] [--out benchmarks/results/sim_render_speed.json]
                                          [--baseline DIR]

--baseline DIR: a source tree of another version (e.g. ``git archive cbf21eb occjax | tar -x -C DIR``);
paper-table3 is then timed alternately with it and with this tree, 3 times each, in subprocesses.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from occjax.sim import SCENARIOS, Simulation
from occjax.sim.optics import _ray_weights


def time_frames(sim: Simulation, n: int) -> float:
    sim.frame(0, with_truth=False)  # warm caches (noise tables)
    t = time.perf_counter()
    for i in range(n):
        sim.frame(i % sim.n_frames, with_truth=False)
    return (time.perf_counter() - t) / n


def full_frame_baseline(sim: Simulation, n: int, supersample: int = 4) -> float:
    """Naive renderer: supersample every pixel of the frame for every LED (no bounding boxes)."""
    cam = sim.camera
    o = (np.arange(supersample) + 0.5) / supersample - 0.5
    t = time.perf_counter()
    for i in range(n):
        pose = sim.trajectory.pose(i % sim.n_frames)
        img = np.zeros((cam.height, cam.width))
        for led in sim.scene.leds:
            for du in o:  # one supersample plane at a time keeps memory bounded
                for dv in o:
                    uu, vv = np.meshgrid(np.arange(cam.width) + du, np.arange(cam.height) + dv)
                    img += _ray_weights(led, cam, pose, uu, vv) / supersample**2
    return (time.perf_counter() - t) / n


AB_SNIPPET = (
    "import time; from occjax.sim import Simulation; s = Simulation('paper-table3', 40, seed=0); s.frame(0, False); "
    "t = time.perf_counter(); [s.frame(i, False) for i in range(40)]; print((time.perf_counter() - t) / 40)"
)


def ab_against(baseline: str, repeats: int = 3) -> dict:
    """paper-table3 ms/frame of a baseline tree and of this one, alternating, in fresh processes."""
    here = str(Path(__file__).resolve().parent.parent)
    out = {"baseline": [], "this": []}
    for _ in range(repeats):
        for key, root in (("baseline", baseline), ("this", here)):
            env = dict(os.environ, PYTHONPATH=root)
            r = subprocess.run([sys.executable, "-c", AB_SNIPPET], env=env, cwd=root, capture_output=True, text=True)
            out[key].append(1e3 * float(r.stdout.strip().splitlines()[-1]))
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=10)
    ap.add_argument("--out", default="benchmarks/results/sim_render_speed.json")
    ap.add_argument("--baseline", default=None, help="source tree of another version to time paper-table3 against")
    args = ap.parse_args()
    res = {"machine": platform.processor() or platform.machine(), "frames": args.frames, "scenarios": {}}
    for name in SCENARIOS:
        sim = Simulation(name, max(args.frames, 2), seed=0, jpeg_in_render=True)
        n = args.frames if sim.camera.width * sim.camera.height < 3e6 else max(2, args.frames // 5)
        ms = 1e3 * time_frames(sim, n)
        res["scenarios"][name] = {"ms_per_frame": ms, "size": [sim.camera.width, sim.camera.height]}
        print(f"{name:24s} {sim.camera.width}x{sim.camera.height}: {ms:7.1f} ms/frame")
    for name in [n for n in SCENARIOS if SCENARIOS[n]().camera.glare is not None]:
        sc = SCENARIOS[name]()
        plain = dataclasses.replace(sc, camera=dataclasses.replace(sc.camera, glare=None))
        sim = Simulation(plain, max(args.frames, 2), seed=0, jpeg_in_render=True)
        ms = 1e3 * time_frames(sim, max(2, args.frames // 5))
        with_glare = res["scenarios"][name]["ms_per_frame"]
        res["scenarios"][name].update(ms_per_frame_without_glare=ms, glare_cost_ratio=with_glare / ms)
        print(f"{name:24s} without glare: {ms:7.1f} ms/frame (glare costs x{with_glare / ms:.2f})")
    sim = Simulation("paper-table3", args.frames, seed=0)
    base = 1e3 * full_frame_baseline(sim, max(1, args.frames // 5))
    ours = res["scenarios"]["paper-table3"]["ms_per_frame"]
    res["paper_table3_full_frame_baseline_ms"] = base
    res["paper_table3_speedup_vs_full_frame"] = base / ours
    print(
        f"paper-table3 full-frame baseline: {base:.0f} ms/frame (geometry only); "
        f"bbox renderer {base / ours:.1f}x faster"
    )
    if args.baseline:
        ab = ab_against(args.baseline)
        res["paper_table3_ab_ms"] = ab
        print(f"paper-table3 A/B (alternating): baseline {np.round(ab['baseline'], 1).tolist()} ms/frame, "
              f"this tree {np.round(ab['this'], 1).tolist()} ms/frame")  # fmt: skip
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(res, indent=1) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

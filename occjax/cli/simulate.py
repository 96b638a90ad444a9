"""``occjax simulate``: render a scenario into a recording (deterministic per seed)."""

from __future__ import annotations

import csv
import time


class _ScenarioNames:
    """The scenario names as argparse ``choices``, read from :mod:`occjax.sim.scenarios` only when a
    ``simulate`` argument is checked or its help printed (that import costs every command ~0.1 s)."""

    def _names(self) -> list[str]:
        from occjax.sim.scenarios import SCENARIOS

        return sorted(SCENARIOS)

    def __contains__(self, name) -> bool:
        return name in self._names()

    def __iter__(self):
        return iter(self._names())


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "simulate",
        help="render a simulated recording (rolling-shutter 2FSOOK/tone LEDs)",
        description="Render a named scenario into an occjax recording directory: frames, meta.json, imu.csv, "
        "truth.csv and truth_leds.csv. Same seed, same recording.",
    )
    p.add_argument(
        "--scenario", default="paper-table3", choices=_ScenarioNames(), metavar="NAME", help="scenario name: %(choices)s"
    )
    p.add_argument("--frames", type=int, default=None, help="number of frames (default: the scenario's)")
    p.add_argument("--seed", type=int, default=0, help="random seed")
    p.add_argument("--out", help="output recording directory (required unless --list)")
    p.add_argument("--jpeg", type=int, default=None, metavar="Q", help="store JPEG frames at quality Q (1..100)")
    p.add_argument(
        "--npy",
        action="store_true",
        help="store the frames as one raw memory-mapped stack frames.npy (read ~100x faster than PNG, "
        "3.4x the bytes; docs/recording-format.md)",
    )
    p.add_argument(
        "--scale",
        type=float,
        default=None,
        metavar="S",
        help="phone-photo scenarios only: a reduced copy (pixels and focal length x S, line time / S: every LED "
        "spans the same subcarrier periods), e.g. 0.25 for quick tests",
    )
    p.add_argument("--overwrite", action="store_true", help="replace an existing recording")
    p.add_argument("--list", action="store_true", help="list the scenarios and exit")
    p.set_defaults(func=run)


def run(args) -> int:
    import numpy as np

    from occjax.sim.scenarios import SCENARIOS, get_scenario
    from occjax.sim.simulation import Simulation

    if args.list:
        for name, make in SCENARIOS.items():
            print(f"{name}: {make().description}")
        return 0
    if not args.out:
        raise ValueError("--out DIR is required")
    if args.jpeg is not None and not 1 <= args.jpeg <= 100:
        raise ValueError(f"--jpeg must be in 1..100, got {args.jpeg}")
    if args.npy and args.jpeg is not None:
        raise ValueError("--npy stores raw frames: give --jpeg or --npy, not both")
    from occjax.cli import refuse_existing

    refuse_existing(args.out, args.overwrite)
    sim = Simulation(
        get_scenario(args.scenario, args.scale), args.frames, args.seed, jpeg_quality=args.jpeg, jpeg_in_render=False
    )
    t0 = time.perf_counter()
    path = sim.write(args.out, frame_format="npy" if args.npy else None, overwrite=args.overwrite, progress=True)
    dt = time.perf_counter() - t0
    cam = sim.camera
    occ = [led for led in sim.scene.leds if led.kind not in ("illumination", "reflection")]
    n_illum = sum(led.kind == "illumination" for led in sim.scene.leds)
    n_refl = len(sim.scene.leds) - len(occ) - n_illum
    vis, bnd = [], []
    with open(path / "truth_leds.csv", newline="") as f:  # stream back what was written
        for r in csv.DictReader(f):
            if r["kind"] not in ("illumination", "reflection"):
                vis.append(r["visible"] == "1")
            if r["kind"] == "occ" and r["visible"] == "1":
                bnd.append(r["boundary_in_image"] == "1")
    vis, bnd = np.array(vis, bool), np.array(bnd, bool)
    offsets = [led.waveform.clock.offset for led in occ]
    print(
        f"wrote {path}: scenario {sim.scenario.name}, seed {sim.seed}, {sim.n_frames} frames "
        f"{cam.width}x{cam.height} ({'npy' if args.npy else f'jpg q={sim.jpeg_quality}' if sim.jpeg_quality else 'png'}) in {dt:.1f} s "
        f"({1e3 * dt / sim.n_frames:.0f} ms/frame)"
    )
    print(
        f"  camera fx={cam.fx:g} px, row time {cam.row_time_s * 1e6:.2f} us ({cam.readout_axis}), exposure "
        f"{cam.exposure_s * 1e6:.0f} us, {cam.fps:g} fps"
    )
    print(
        f"  {len(occ)} {sim.scenario.scheme} LEDs (ids {[led.led_id for led in occ]}), {n_illum} illumination LEDs"
        f"{f', {n_refl} mirror images' if n_refl else ''}; clock offsets {', '.join(f'{o * 100:+.2f}%' for o in offsets)}"
    )
    if vis.size:
        print(f"  modulated LED visible in {100 * vis.mean():.1f}% of LED-frames", end="")
        if bnd.size:
            share = 100 * bnd.mean()
            print(f"; symbol boundary inside the LED image in {share:.1f}% of visible OCC LED-frames", end="")
        print()
    return 0

"""End to end: what a user waits for, from a cold process, against a previous commit and a naive pipeline.

    python benchmarks/bench_e2e.py [--baseline REF] [--sizes 1,10,100,1000,10000] [--rounds 2]
                                   [--out benchmarks/results/e2e.json]

Every number is the wall clock of a fresh ``python -m occjax fit`` process (interpreter start-up,
imports, compilation, I/O, figures and all), measured in the same run for three programs on the
same recordings:

- ``current``: this checkout; ``baseline``: ``--baseline REF`` (``git archive`` of that commit,
  default ``HEAD``); ``naive``: ``benchmarks/naive_pipeline.py`` (threshold + FFT +
  ``cv2.solvePnP`` per frame, no JAX).

Measurements (rounds alternate the programs; the minimum over rounds is quoted, the machine is
shared):

1. ``job``: 4 paper-table3 recordings x 150 frames (600x800 PNG): ``cold`` (an empty JAX
   compilation cache), ``warm`` (the cache filled by the cold run), ``jobs2`` (warm, ``--jobs 2``);
   for the current program also ``fast``: the same frames as ``.npy`` stacks with ``--no-figures``.
2. ``steady``: CPU per frame and per stage of one core in steady state (``bench_steady``'s child:
   a process pinned to one CPU fits a 150-frame warm-up recording, then the 600 frames).
3. ``scaling``: time per frame vs frames per recording (``--sizes``; one recording whose frame list
   cycles over 150 simulated frames, so every frame is read and decoded from disk), warm cache,
   fresh process; peak RSS of each process (``os.wait4``). Sizes above ``--compare-max`` run the
   current code only.

Each program has its own JAX compilation cache and exported-program folder (``cold`` empties both).

Writes the JSON (``--out``) and ``docs/figures/e2e_time_per_frame.png``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_common import DATA, SEEDS, Programs, current_revision, cycled, revision, simulate  # noqa: E402


def best(runs: list[dict]) -> dict:
    """The run with the least wall time, with every round's wall time."""
    b = dict(min(runs, key=lambda r: r["wall_s"]))
    b["wall_s_rounds"] = [r["wall_s"] for r in runs]
    return b


def figure(scaling: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for name, style in (("current", "o-"), ("baseline", "s--"), ("naive", "^:")):
        pts = sorted((int(n), r["wall_s"] / int(n)) for n, r in scaling.get(name, {}).items())
        if pts:
            ax.loglog([p[0] for p in pts], [1e3 * p[1] for p in pts], style, label=name)
    ax.set_xlabel("frames in the recording")
    ax.set_ylabel("wall time per frame (ms), fresh process")
    ax.set_title("occjax fit end to end (paper-table3 600x800 PNG, 2 cores)")
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, metadata={"Software": None})


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", default="HEAD", help="git ref of the previous commit ('' to skip)")
    ap.add_argument("--sizes", default="1,10,100,1000,10000")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument(
        "--compare-max", type=int, default=1000, help="sizes above this are run for the current code only (memory)"
    )
    ap.add_argument("--parts", default="job,steady,scaling", help="which measurements (comma separated)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "e2e.json"))
    ap.add_argument("--figure", default=str(ROOT / "docs" / "figures" / "e2e_time_per_frame.png"))
    args = ap.parse_args()
    recs = [simulate(DATA / f"rec{k}", s) for k, s in enumerate(SEEDS)]
    npy_recs = [simulate(DATA / f"rec{k}-npy", s, npy=True) for k, s in enumerate(SEEDS)]
    sizes = [int(s) for s in args.sizes.split(",") if s]
    result = {
        "machine": {
            "python": platform.python_version(),
            "cpu": platform.processor() or platform.machine(),
            "cores": os.cpu_count(),
            "load_avg_start": os.getloadavg(),
        },
        "current": current_revision(),
        "baseline": revision(args.baseline),
        "recordings": f"4 x 150 frames paper-table3 600x800 PNG (seeds {SEEDS})",
    }
    parts = set(args.parts.split(","))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)

    def save():  # after every part: a later failure keeps what was measured
        result["machine"]["load_avg_end"] = os.getloadavg()
        out.write_text(json.dumps(result, indent=1) + "\n")

    with tempfile.TemporaryDirectory(prefix="bench_e2e-") as tmp:
        progs = Programs(Path(tmp), args.baseline or None)
        names = list(progs.trees)
        if "job" in parts:
            result["job"] = job_part(progs, names, recs, args.rounds, npy_recs)
            save()
        if "steady" in parts:  # (bench_steady's child: one pinned core, per-stage CPU)
            from bench_steady import run_child

            warm150 = simulate(DATA / "warmup150", 98)
            result["steady_one_core"] = {
                n: run_child(progs, n, warm150, recs, Path(tmp) / f"steady-{n}", own_cache=True) for n in names
            }
            print(json.dumps(result["steady_one_core"], indent=1), flush=True)
            save()
        if "scaling" in parts:
            scaling = result["scaling"] = {n: {} for n in [*names, "naive"]}
            for size in sizes:
                rec = cycled(recs[0], size)
                compared = size <= args.compare_max
                for n in names if compared else ["current"]:
                    scaling[n][str(size)] = progs.fit(n, [rec])
                if compared:
                    scaling["naive"][str(size)] = progs.naive([rec])
                print(
                    size,
                    {n: round(r[str(size)]["wall_s"], 2) for n, r in scaling.items() if str(size) in r},
                    flush=True,
                )
                save()
            result["memory"] = {
                "frames": max(sizes),
                "peak_rss_mib": scaling["current"][str(max(sizes))]["rss_mib"],
                "limit_mib": 2048,
            }
            save()
            figure(scaling, Path(args.figure))
    print(f"wrote {out}" + (f" and {args.figure}" if "scaling" in parts else ""))


def job_part(progs: Programs, names: list[str], recs: list[Path], rounds: int, npy_recs: list[Path]) -> dict:
    """The 600-frame job: cold, warm and --jobs 2 per program, the current program's fast path
    (the same frames as ``.npy`` stacks, ``--no-figures``; warm, serial and ``--jobs 2``), and the
    naive pipeline."""
    job: dict = {f"{n}_{k}": [] for n in names for k in ("cold", "warm", "jobs2")}
    job.update(current_fast=[], current_fast_jobs2=[], naive=[])
    for rnd in range(rounds):
        for n in names:
            shutil.rmtree(progs.caches[n], ignore_errors=True)
            shutil.rmtree(progs.exports[n], ignore_errors=True)
            job[f"{n}_cold"].append(progs.fit(n, recs))
            job[f"{n}_warm"].append(progs.fit(n, recs))
            job[f"{n}_jobs2"].append(progs.fit(n, recs, "--jobs", "2"))
            if n == "current":
                job["current_fast"].append(progs.fit(n, npy_recs, "--no-figures"))
                job["current_fast_jobs2"].append(progs.fit(n, npy_recs, "--no-figures", "--jobs", "2"))
        job["naive"].append(progs.naive(recs))
        print(f"round {rnd}:", {k: round(v[-1]["wall_s"], 2) for k, v in job.items()}, flush=True)
    job = {k: best(v) for k, v in job.items()}
    job["current_vs_naive"] = job["naive"]["wall_s"] / job["current_warm"]["wall_s"]
    job["current_jobs2_vs_naive"] = job["naive"]["wall_s"] / job["current_jobs2"]["wall_s"]
    job["current_jobs2_scaling"] = job["current_warm"]["wall_s"] / job["current_jobs2"]["wall_s"]
    job["current_fast_vs_naive"] = job["naive"]["wall_s"] / job["current_fast"]["wall_s"]
    job["current_fast_jobs2_vs_naive"] = job["naive"]["wall_s"] / job["current_fast_jobs2"]["wall_s"]
    job["current_fast_jobs2_scaling"] = job["current_fast"]["wall_s"] / job["current_fast_jobs2"]["wall_s"]
    if "baseline" in progs.trees:
        job["current_vs_baseline_warm"] = job["baseline_warm"]["wall_s"] / job["current_warm"]["wall_s"]
        job["current_vs_baseline_cold"] = job["baseline_cold"]["wall_s"] / job["current_cold"]["wall_s"]
    print(json.dumps(job, indent=1), flush=True)
    return job


if __name__ == "__main__":
    main()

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
   compilation cache), ``warm`` (the cache filled by the cold run), ``jobs2`` (warm, ``--jobs 2``).
2. ``steady``: frames/s of one core in steady state: a process pinned to one CPU fits a warm-up
   recording, then the 600 frames (``occjax.fit.fit`` in-process, figures included).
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
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "benchmarks" / "data" / "e2e"
SEEDS = (101, 102, 103, 104)
N_FRAMES = 150


def simulate(path: Path, seed: int, frames: int = N_FRAMES, extra: tuple[str, ...] = ()) -> Path:
    if not (path / "meta.json").is_file():
        cmd = [sys.executable, "-m", "occjax", "simulate", "--scenario", "paper-table3", "--frames", str(frames)]
        cmd += ["--seed", str(seed), "--out", str(path), "--overwrite", *extra]
        subprocess.run(cmd, check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
    return path


def cycled(src: Path, n: int) -> Path:
    """A recording of ``n`` frames whose frame list cycles over ``src``'s (absolute paths)."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_fit import cycled_recording

    return cycled_recording(src, n, DATA)


def timed(cmd: list[str], cwd: Path, env: dict) -> dict:
    """Wall time and peak RSS of one child process (``os.wait4`` reaps it with its own rusage)."""
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=out, stderr=err, text=True)
        _, status, ru = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        proc.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        if proc.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} failed ({proc.returncode}):\n{err.read()[-3000:]}")
        return {"wall_s": wall, "rss_mib": ru.ru_maxrss / 1024, "stdout": out.read()}


class Programs:
    """How to run ``fit`` for each program, with its own JAX cache folder."""

    def __init__(self, tmp: Path, baseline: str | None):
        self.tmp = tmp
        self.trees = {"current": ROOT}
        if baseline:
            arch = subprocess.run(
                ["git", "-C", str(ROOT), "archive", baseline, "occjax"], capture_output=True, check=True
            )
            d = tmp / "baseline"
            d.mkdir()
            subprocess.run(["tar", "-x", "-C", str(d)], input=arch.stdout, check=True)
            self.trees["baseline"] = d
        # each program its own compilation cache and exported programs (occjax.compiled): a cold
        # run empties both
        self.caches = {name: tmp / f"cache-{name}" for name in self.trees}
        self.exports = {name: tmp / f"export-{name}" for name in self.trees}
        self.n_out = 0

    def env(self, name: str, one_core: bool = False) -> dict:
        env = {
            **os.environ,
            "OCCJAX_JAX_CACHE": str(self.caches[name]),
            "OCCJAX_EXPORT_CACHE": str(self.exports[name]),
            "PYTHONPATH": str(self.trees[name]),
        }
        if one_core:
            env.update(OMP_NUM_THREADS="1", XLA_FLAGS="--xla_cpu_multi_thread_eigen=false")
        return env

    def fit(self, name: str, recs: list[Path], *args: str) -> dict:
        self.n_out += 1
        out = self.tmp / f"out-{self.n_out}"
        cmd = [sys.executable, "-m", "occjax", "fit", *map(str, recs), "--out", str(out), "--no-progress", *args]
        r = timed(cmd, self.trees[name], self.env(name))
        summary = json.loads((out / "summary.json").read_text())
        r.update(
            frames=summary["n_frames"],
            frames_ok=summary["n_frames_ok"],
            error_median_m=(summary["error_m"] or {}).get("median"),
        )
        r.pop("stdout")
        shutil.rmtree(out, ignore_errors=True)
        return r

    def naive(self, recs: list[Path]) -> dict:
        cmd = [sys.executable, str(ROOT / "benchmarks" / "naive_pipeline.py"), *map(str, recs)]
        r = timed(cmd, ROOT, dict(os.environ))
        lines = [json.loads(ln) for ln in r.pop("stdout").splitlines() if ln.startswith("{")]
        errs = [x["median_error_m"] for x in lines if x["median_error_m"] is not None]
        r.update(frames=sum(x["frames"] for x in lines), frames_ok=sum(x["located"] for x in lines))
        r["error_median_m"] = sorted(errs)[len(errs) // 2] if errs else None
        return r


STEADY = r"""
import json, sys, tempfile, time
from occjax.fit import fit
warm, recs = sys.argv[1], sys.argv[2:]
with tempfile.TemporaryDirectory() as d:
    fit([warm], d + "/warm", progress=False)
    t0 = time.perf_counter(); c0 = time.process_time()
    s = fit(recs, d + "/run", progress=False)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
print(json.dumps({"frames": s["n_frames"], "wall_s": wall, "cpu_s": cpu, "frames_per_s": s["n_frames"] / wall}))
"""


def steady(progs: Programs, name: str, warm: Path, recs: list[Path]) -> dict:
    cmd = [sys.executable, "-c", STEADY, str(warm), *map(str, recs)]
    if shutil.which("taskset"):
        cmd = ["taskset", "-c", "0", *cmd]
    r = timed(cmd, progs.trees[name], progs.env(name, one_core=True))
    return {**json.loads(r["stdout"].strip().splitlines()[-1]), "rss_mib": r["rss_mib"]}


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
    warm_rec = simulate(DATA / "warmup", 99, frames=20)
    sizes = [int(s) for s in args.sizes.split(",") if s]
    base_rev = (
        subprocess.run(
            ["git", "-C", str(ROOT), "rev-parse", "--short", args.baseline], capture_output=True, text=True
        ).stdout.strip()
        if args.baseline
        else None
    )
    head = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True
    ).stdout.strip()
    dirty = bool(
        subprocess.run(
            ["git", "-C", str(ROOT), "status", "--porcelain", "occjax"], capture_output=True, text=True
        ).stdout.strip()
    )
    result = {
        "machine": {
            "python": platform.python_version(),
            "cpu": platform.processor() or platform.machine(),
            "cores": os.cpu_count(),
            "load_avg_start": os.getloadavg(),
        },
        "current": head + ("+uncommitted" if dirty else ""),
        "baseline": base_rev,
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
            result["job"] = job_part(progs, names, recs, args.rounds)
            save()
        if "steady" in parts:
            result["steady_one_core"] = {n: steady(progs, n, warm_rec, recs) for n in names}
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


def job_part(progs: Programs, names: list[str], recs: list[Path], rounds: int) -> dict:
    """The 600-frame job: cold, warm and --jobs 2 per program, and the naive pipeline."""
    job: dict = {f"{n}_{k}": [] for n in names for k in ("cold", "warm", "jobs2")}
    job["naive"] = []
    for rnd in range(rounds):
        for n in names:
            shutil.rmtree(progs.caches[n], ignore_errors=True)
            shutil.rmtree(progs.exports[n], ignore_errors=True)
            job[f"{n}_cold"].append(progs.fit(n, recs))
            job[f"{n}_warm"].append(progs.fit(n, recs))
            job[f"{n}_jobs2"].append(progs.fit(n, recs, "--jobs", "2"))
        job["naive"].append(progs.naive(recs))
        print(f"round {rnd}:", {k: round(v[-1]["wall_s"], 2) for k, v in job.items()}, flush=True)
    job = {k: best(v) for k, v in job.items()}
    job["current_vs_naive"] = job["naive"]["wall_s"] / job["current_warm"]["wall_s"]
    job["current_jobs2_vs_naive"] = job["naive"]["wall_s"] / job["current_jobs2"]["wall_s"]
    job["current_jobs2_scaling"] = job["current_warm"]["wall_s"] / job["current_jobs2"]["wall_s"]
    if "baseline" in progs.trees:
        job["current_vs_baseline_warm"] = job["baseline_warm"]["wall_s"] / job["current_warm"]["wall_s"]
        job["current_vs_baseline_cold"] = job["baseline_cold"]["wall_s"] / job["current_cold"]["wall_s"]
    print(json.dumps(job, indent=1), flush=True)
    return job


if __name__ == "__main__":
    main()

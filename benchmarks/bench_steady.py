"""Steady-state cost of ``occjax fit`` per frame and per stage, on one core, against a previous commit.

    python benchmarks/bench_steady.py [--baseline REF] [--rounds 2] [--out benchmarks/results/steady.json]

For each program (``current``: this checkout; ``baseline``: ``git archive`` of REF, default
``HEAD``) a fresh child process pinned to one CPU (``taskset -c 0``; OpenMP and XLA's Eigen pool
single-threaded) fits a warm-up recording of the same shapes as the timed ones (150 frames: the
same padding buckets, so nothing is compiled in the timed part), then the 600 frames of
``bench_e2e`` (4 paper-table3 recordings x 150 frames, 600x800 PNG) with ``occjax.fit.fit``
(figures and all); with ``--fast`` also ``current_fast`` (and ``baseline_fast``): the code on
the same frames stored as ``.npy`` stacks (memory-mapped, no PNG decoding), ``figures=False``. Rounds alternate the programs; the minimum CPU time over rounds is quoted, and
the ratios are of the same run. ``naive``: ``benchmarks/naive_pipeline.py`` on the same frames,
pinned the same way (CPU time from ``os.wait4``).

Stages (CPU s of the timed part): ``decode`` (:func:`occjax.decode.decode_recording`: reading and
decoding the frames), ``recording_model`` (:func:`occjax.locate.solve_recording_frames`),
``model_check`` (:func:`occjax.locate.check_and_repair`), ``figures`` (the recording and run
figures), ``other`` the rest (result records, CSV/JSON writing).

Outputs: every program's ``frames.csv`` of the 600 frames is compared with the baseline's
(status per frame identical; largest absolute difference of each numeric column), so a speed-up
that changed a result shows here.
"""

from __future__ import annotations

import argparse
import csv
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
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_common import DATA, SEEDS, Programs, current_revision, revision, simulate  # noqa: E402

CHILD = r"""
import json, sys, time
import occjax.decode, occjax.fit.figures, occjax.locate
from occjax.fit import fit

cpu = {}

def timed(mod, name, key):
    fn = getattr(mod, name)
    def wrapper(*a, **k):
        c0 = time.process_time()
        try:
            return fn(*a, **k)
        finally:
            cpu[key] = cpu.get(key, 0.0) + time.process_time() - c0
    setattr(mod, name, wrapper)

timed(occjax.decode, "decode_recording", "decode")
timed(occjax.locate, "solve_recording_frames", "recording_model")
timed(occjax.locate, "check_and_repair", "model_check")
timed(occjax.fit.figures, "recording_figures", "figures")
timed(occjax.fit.figures, "run_figures", "figures")
warm, out, figures, recs = sys.argv[1], sys.argv[2], sys.argv[3] == "1", sys.argv[4:]
kw = {} if figures else {"figures": False}  # (a baseline without the option draws them)
fit([warm], out + "-warm", progress=False, **kw)
cpu.clear()
t0 = time.perf_counter(); c0 = time.process_time()
s = fit(recs, out, progress=False, **kw)
wall, total = time.perf_counter() - t0, time.process_time() - c0
cpu["other"] = total - sum(cpu.values())
print(json.dumps({"frames": s["n_frames"], "frames_ok": s["n_frames_ok"], "wall_s": wall, "cpu_s": total,
                  "cpu_stage_s": cpu, "error_median_m": (s["error_m"] or {}).get("median")}))
"""

ONE_CORE = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
XLA_ONE = "--xla_cpu_multi_thread_eigen=false"


def pinned(cmd: list[str]) -> list[str]:
    return ["taskset", "-c", "0", *cmd] if shutil.which("taskset") else cmd


def run_child(
    progs: Programs, name: str, warm: Path, recs: list[Path], out: Path, own_cache: bool, figures: bool = True
) -> dict:
    env = {**progs.env(name), **ONE_CORE, "XLA_FLAGS": XLA_ONE}
    if not own_cache:  # the user's caches (~/.cache/occjax): the steady state is measured, not compilation
        env.pop("OCCJAX_JAX_CACHE"), env.pop("OCCJAX_EXPORT_CACHE")
    cmd = pinned([sys.executable, "-c", CHILD, str(warm), str(out), "1" if figures else "0", *map(str, recs)])
    p = subprocess.run(cmd, cwd=progs.trees[name], env=env, capture_output=True, text=True)
    if p.returncode != 0:
        raise RuntimeError(f"{name} failed:\n{p.stderr[-3000:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def run_naive(recs: list[Path]) -> dict:
    cmd = pinned([sys.executable, str(ROOT / "benchmarks" / "naive_pipeline.py"), *map(str, recs)])
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=ROOT, env={**os.environ, **ONE_CORE}, stdout=subprocess.PIPE, text=True)
    out = proc.stdout.read()
    _, _, ru = os.wait4(proc.pid, 0)
    lines = [json.loads(ln) for ln in out.splitlines() if ln.startswith("{")]
    return {
        "frames": sum(x["frames"] for x in lines),
        "frames_ok": sum(x["located"] for x in lines),
        "wall_s": time.perf_counter() - t0,
        "cpu_s": ru.ru_utime + ru.ru_stime,
    }


def read_rows(folder: Path) -> list[dict]:
    with open(folder / "frames.csv", newline="") as f:
        return list(csv.DictReader(f))


def compare(a: list[dict], b: list[dict]) -> dict:
    """Status mismatches and the largest absolute difference of each numeric column (a vs b)."""
    if len(a) != len(b):
        return {"same_rows": False, "rows": [len(a), len(b)]}
    key = lambda r: (r["recording"], int(r["frame"]))
    a, b = sorted(a, key=key), sorted(b, key=key)
    status = sum(x["status"] != y["status"] for x, y in zip(a, b, strict=True))
    diff: dict[str, float] = {}
    text: dict[str, int] = {}
    for x, y in zip(a, b, strict=True):
        for k in x:
            try:
                u, v = float(x[k]), float(y[k])
            except ValueError:
                text[k] = text.get(k, 0) + (x[k] != y[k])
                continue
            if u != u and v != v:  # both NaN
                continue
            diff[k] = max(diff.get(k, 0.0), abs(u - v) if (u == u and v == v) else float("inf"))
    return {
        "same_rows": True,
        "status_mismatches": status,
        "text_mismatches": {k: n for k, n in text.items() if n},
        "max_abs_diff": {k: d for k, d in diff.items() if d},
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", default="HEAD", help="git ref of the previous commit ('' to skip)")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument(
        "--own-cache", action="store_true", help="each program its own empty JAX caches (the warm-up compiles)"
    )
    ap.add_argument(
        "--fast",
        action="store_true",
        help="also the current code on the same frames as .npy stacks, without figures ('current_fast')",
    )
    ap.add_argument("--recordings", type=int, default=len(SEEDS), help="time the first N of the 4 recordings")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "steady.json"))
    args = ap.parse_args()
    seeds = SEEDS[: args.recordings]
    recs = [simulate(DATA / f"rec{k}", s) for k, s in enumerate(seeds)]
    warm = simulate(DATA / "warmup150", 98)
    npy = {"recs": [simulate(DATA / f"rec{k}-npy", s, npy=True) for k, s in enumerate(seeds)]} if args.fast else {}
    if npy:
        npy["warm"] = simulate(DATA / "warmup150-npy", 98, npy=True)
    result = {
        "machine": {"python": platform.python_version(), "cores": os.cpu_count(), "load_avg_start": os.getloadavg()},
        "current": current_revision(),
        "baseline": revision(args.baseline),
        "recordings": f"{len(seeds)} x 150 frames paper-table3 600x800 PNG (seeds {seeds}); warm-up 150 frames (seed 98)",
        "setup": "one pinned core (taskset -c 0), OMP/BLAS 1 thread, " + XLA_ONE,
    }
    runs: dict[str, list[dict]] = {}
    with tempfile.TemporaryDirectory(prefix="bench_steady-") as tmp:
        progs = Programs(Path(tmp), args.baseline or None)
        names = list(progs.trees) + ([f"{t}_fast" for t in progs.trees] if npy else [])
        outs = {}
        for rnd in range(args.rounds):
            for name in names if rnd % 2 == 0 else names[::-1]:
                out = Path(tmp) / f"out-{name}-{rnd}"
                if name.endswith("_fast"):
                    tree = name.removesuffix("_fast")
                    r = run_child(progs, tree, npy["warm"], npy["recs"], out, args.own_cache, figures=False)
                else:
                    r = run_child(progs, name, warm, recs, out, args.own_cache)
                runs.setdefault(name, []).append(r)
                outs.setdefault(name, out)
                print(
                    rnd, name, round(r["cpu_s"], 2), {k: round(v, 2) for k, v in r["cpu_stage_s"].items()}, flush=True
                )
            runs.setdefault("naive", []).append(run_naive(recs))
            print(rnd, "naive", round(runs["naive"][-1]["cpu_s"], 2), flush=True)
        best = {
            k: dict(min(v, key=lambda r: r["cpu_s"]), cpu_s_rounds=[r["cpu_s"] for r in v]) for k, v in runs.items()
        }
        for b in best.values():
            b["cpu_ms_per_frame"] = 1e3 * b["cpu_s"] / b["frames"]
            b["frames_per_cpu_s"] = b["frames"] / b["cpu_s"]
        result["runs"] = best
        result["current_vs_naive_cpu"] = best["naive"]["cpu_s"] / best["current"]["cpu_s"]
        if "baseline" in best:
            result["current_vs_baseline_cpu"] = best["baseline"]["cpu_s"] / best["current"]["cpu_s"]
            result["outputs_vs_baseline"] = compare(read_rows(outs["current"]), read_rows(outs["baseline"]))
        if npy:
            result["current_fast_vs_naive_cpu"] = best["naive"]["cpu_s"] / best["current_fast"]["cpu_s"]
            result["current_fast_vs_current_cpu"] = best["current"]["cpu_s"] / best["current_fast"]["cpu_s"]
            fast = [{**r, "recording": r["recording"].removesuffix("-npy")} for r in read_rows(outs["current_fast"])]
            result["outputs_fast_vs_current"] = compare(fast, read_rows(outs["current"]))
            if "baseline_fast" in best:
                result["current_fast_vs_baseline_fast_cpu"] = (
                    best["baseline_fast"]["cpu_s"] / best["current_fast"]["cpu_s"]
                )
    result["machine"]["load_avg_end"] = os.getloadavg()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps({k: v for k, v in result.items() if k != "runs"}, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()

"""What a user waits for before the first frame: interpreter + imports + parser of the command line.

    python benchmarks/bench_cli_startup.py [--baseline REF] [--rounds 5] [--cases help,parser,imports,locate,demo]
                                           [--out benchmarks/results/cli_startup.json]

Each command runs in a fresh interpreter (``nice -n 10``), for this checkout and for ``--baseline``
(``git archive`` of that commit), alternating; reported: wall seconds and the child's CPU seconds
(user + system, ``os.wait4``), median over the rounds. On a shared machine the CPU time and the
same-run ratios carry over, the wall time does not.

- ``help``: ``occjax locate --help``;
- ``parser``: ``occjax.cli.build_parser()`` (what every command runs first);
- ``imports``: the CPU of each import on the ``locate`` path, in its order (numpy, cv2, jax, jaxtyping,
  equinox, lineax, optimistix, scipy.special/optimize/linalg, occjax's decoder, geometry, locate);
- ``locate`` / ``demo``: ``occjax locate --json datasets/default`` / ``occjax demo``, warm (one unmeasured
  run per tree first fills the JAX and exported-program caches).
- ``coldstart``: what a fresh clone's user waits for: ``occjax demo`` in a ``git archive`` of HEAD
  (and of ``--baseline``) with empty export and JAX caches (``cold``), then again with the caches
  it filled (``warm``); each round new archives and caches. HEAD's archive carries the shipped
  programs (``occjax.shipped``) as a clone does.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CASES = ("help", "parser", "imports", "locate", "demo", "coldstart")
IMPORTS = (
    "numpy cv2 jax jaxtyping equinox lineax optimistix scipy.special scipy.optimize scipy.linalg "
    "occjax.cli occjax.io occjax.decode occjax.geometry occjax.compiled occjax.locate occjax.cli.locate"
).split()
IMPORT_PROBE = (
    "import importlib, json, sys, time\nout = {}\nfor m in sys.argv[1:]:\n    t = time.process_time()\n"
    "    importlib.import_module(m)\n    out[m] = time.process_time() - t\nprint(json.dumps(out))"
)


def command(case: str) -> list[str]:
    py = [sys.executable]
    return {
        "help": py + ["-m", "occjax", "locate", "--help"],
        "parser": py + ["-c", "from occjax.cli import build_parser; build_parser()"],
        "imports": py + ["-c", IMPORT_PROBE, *IMPORTS],
        "locate": py + ["-m", "occjax", "locate", "--json", "--no-progress", str(ROOT / "datasets" / "default")],
        "demo": py + ["-m", "occjax", "demo"],
    }[case]


def timed(cmd: list[str], tree: Path, **extra_env: str) -> dict:
    """Wall and CPU seconds of one fresh process (its stdout kept for ``imports``)."""
    env = {**os.environ, "PYTHONPATH": str(tree), **extra_env}
    with tempfile.TemporaryFile() as out:
        t0 = time.perf_counter()
        proc = subprocess.Popen(["nice", "-n", "10", *cmd], cwd=tree, env=env, stdout=out, stderr=subprocess.DEVNULL)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        proc.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        text = out.read().decode()
    if proc.returncode != 0:
        raise RuntimeError(f"{cmd} failed in {tree} (exit {proc.returncode})")
    return {"wall_s": wall, "cpu_s": usage.ru_utime + usage.ru_stime, "stdout": text}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--baseline", default=None, help="git ref measured in the same run (default: none)")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--cases", default="help,parser,imports")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "cli_startup.json"))
    args = ap.parse_args()
    cases = tuple(c for c in args.cases.split(",") if c)
    if unknown := set(cases) - set(CASES):
        raise SystemExit(f"unknown cases: {sorted(unknown)}")
    head = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True
    ).stdout.strip()
    trees = {f"this ({head})": ROOT}
    tmp = tempfile.TemporaryDirectory()
    if args.baseline:
        base = Path(tmp.name) / "baseline"
        base.mkdir()
        archive = subprocess.run(["git", "archive", args.baseline], cwd=ROOT, capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", str(base)], input=archive, check=True)

        if not (base / "datasets" / "default").exists():
            (base / "datasets").mkdir(exist_ok=True)
            (base / "datasets" / "default").symlink_to(ROOT / "datasets" / "default")
        trees[f"baseline ({args.baseline})"] = base

    def archive(ref: str, dest: Path) -> Path:
        """A fresh clone's files (``git archive``; datasets/default linked where the ref lacks it)."""
        shutil.rmtree(dest, ignore_errors=True)
        dest.mkdir(parents=True)
        data = subprocess.run(["git", "archive", ref], cwd=ROOT, capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", str(dest)], input=data, check=True)
        if not (dest / "datasets" / "default").exists():
            (dest / "datasets").mkdir(exist_ok=True)
            (dest / "datasets" / "default").symlink_to(ROOT / "datasets" / "default")
        return dest

    def coldstart(name: str, r: int) -> dict:
        ref = "HEAD" if name.startswith("this") else args.baseline
        work = Path(tmp.name) / f"cold-{r}-{'this' if ref == 'HEAD' else 'base'}"
        clone = archive(ref, work / "clone")
        caches = {"OCCJAX_JAX_CACHE": str(work / "jax"), "OCCJAX_EXPORT_CACHE": str(work / "export")}
        out = {}
        for mode in ("cold", "warm"):
            res = timed(command("demo"), clone, **caches)
            solve = re.search(r"solve ([0-9.]+) s", res.pop("stdout"))
            out[mode] = {**res, "solve_s": float(solve.group(1)) if solve else None}
        shutil.rmtree(work, ignore_errors=True)
        return out

    for case in cases:
        if case in ("locate", "demo"):
            for tree in trees.values():
                timed(command(case), tree)  # warm-up: fills the caches
    runs = {name: {c: [] for c in cases} for name in trees}
    for r in range(args.rounds):
        for case in cases:
            order = list(trees.items()) if r % 2 == 0 else list(trees.items())[::-1]
            for name, tree in order:
                if case == "coldstart":
                    res = coldstart(name, r)
                    runs[name][case].append(res)
                    for mode, m in res.items():
                        print(
                            f"round {r} {case} {mode} {name:24s} wall {m['wall_s']:7.2f} s  cpu {m['cpu_s']:6.2f} s  solve {m['solve_s']} s",
                            flush=True,
                        )
                    continue
                res = timed(command(case), tree)
                if case == "imports":
                    res["per_module_cpu_s"] = json.loads(res["stdout"].strip().splitlines()[-1])
                res.pop("stdout")
                runs[name][case].append(res)
                print(
                    f"round {r} {case:8s} {name:24s} wall {res['wall_s']:7.2f} s  cpu {res['cpu_s']:6.2f} s", flush=True
                )
    summary = {}
    for name, per_case in runs.items():
        summary[name] = {}
        for case, rs in per_case.items():
            if case == "coldstart":
                summary[name][case] = {
                    mode: {k: statistics.median(x[mode][k] for x in rs) for k in ("wall_s", "cpu_s", "solve_s")}
                    for mode in ("cold", "warm")
                }
                continue
            s = {k: statistics.median(x[k] for x in rs) for k in ("wall_s", "cpu_s")}
            if case == "imports":
                s["per_module_cpu_s"] = {m: statistics.median(x["per_module_cpu_s"][m] for x in rs) for m in IMPORTS}
            summary[name][case] = s
    for name, per_case in summary.items():
        for case, s in per_case.items():
            for mode, m in s.items() if case == "coldstart" else [("", s)]:
                print(f"median {case:8s} {mode:4s} {name:24s} wall {m['wall_s']:7.2f} s  cpu {m['cpu_s']:6.2f} s")
        if "imports" in per_case:
            print(
                "  import CPU (ms):",
                ", ".join(f"{m} {1000 * v:.0f}" for m, v in per_case["imports"]["per_module_cpu_s"].items()),
            )
    load = os.getloadavg()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(
        json.dumps(
            {
                "machine": platform.processor() or platform.machine(),
                "cpus": os.cpu_count(),
                "load_avg_end": load,
                "rounds": args.rounds,
                "median": summary,
                "runs": runs,
            },
            indent=1,
        )
    )
    print("wrote", args.out)


if __name__ == "__main__":
    main()

"""What bench_e2e and bench_steady share: the recordings, and how each program runs ``occjax fit``.

``simulate(path, seed)``: a paper-table3 recording of 150 frames (600x800 PNG, or a ``.npy`` stack
with ``npy=True``: the same pixels) written once; ``cycled(src, n)``: ``n`` frames cycling over
``src``'s files; ``Programs``: this checkout and ``git archive`` of a baseline ref, each with its
own JAX compilation cache and exported programs.
"""

from __future__ import annotations

import json
import os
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


def revision(ref: str | None) -> str | None:
    """Short git hash of ``ref`` in this checkout (None for an empty ref)."""
    if not ref:
        return None
    return subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "--short", ref], capture_output=True, text=True
    ).stdout.strip()


def current_revision() -> str:
    """HEAD's short hash, with ``+uncommitted`` when occjax/ has changes git has not committed."""
    dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "occjax"], capture_output=True, text=True)
    return revision("HEAD") + ("+uncommitted" if dirty.stdout.strip() else "")


def simulate(path: Path, seed: int, frames: int = N_FRAMES, extra: tuple[str, ...] = (), npy: bool = False) -> Path:
    if not (path / "meta.json").is_file():
        cmd = [sys.executable, "-m", "occjax", "simulate", "--scenario", "paper-table3", "--frames", str(frames)]
        cmd += ["--seed", str(seed), "--out", str(path), "--overwrite", *extra, *(["--npy"] if npy else [])]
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

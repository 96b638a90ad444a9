"""``occjax fit``: decode and solve many recordings, resumably, in parallel, optionally on Dask.

Each recording is one task (:func:`run_recording`): decode every frame (streamed), solve all frames
batched, write the recording's result folder atomically, return its summary. The driver skips
recordings whose folder is complete with the same settings and input, records a failed recording
with its reason instead of stopping, and rebuilds the run summary from the per-recording folders,
so an interrupted run restarted with the same command ends with the same result.
"""

from __future__ import annotations

import concurrent.futures as cf
import glob
import hashlib
import json
import multiprocessing as mp
import os
import platform
import time
import traceback
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from occjax.fit.store import (
    RecordingStore,
    input_fingerprint,
    read_frames_csv,
    write_json_atomic,
    write_tables,
)
from occjax.locate_settings import LocateSettings


@dataclass(frozen=True)
class FitSettings(LocateSettings):
    """What determines a fit's result (hashed into ``settings_key``): the locate settings and the
    content of the calibration file."""

    calibration_sha1: str | None = field(default=None, compare=False)

    def key(self) -> str:
        d = asdict(self)
        d.pop("calibration")  # the content counts, not where the file sits
        return hashlib.sha1(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]

    @classmethod
    def create(cls, **kw) -> FitSettings:
        cal = kw.get("calibration")
        if cal is not None:
            p = Path(cal)
            if not p.is_file():
                raise FileNotFoundError(f"calibration file {p} not found")
            kw["calibration"] = str(p.resolve())
            kw["calibration_sha1"] = hashlib.sha1(p.read_bytes()).hexdigest()
        return cls(**kw)


def expand_inputs(items: list[str]) -> list[Path]:
    """Recording folders from paths and globs; a folder holding recordings is expanded one level."""
    out: list[Path] = []
    for item in items:
        matches = sorted(glob.glob(item)) or [item]
        for m in matches:
            p = Path(m)
            if (p / "meta.json").is_file():
                out.append(p)
            elif p.is_dir() and any((c / "meta.json").is_file() for c in p.iterdir() if c.is_dir()):
                out.extend(sorted(c for c in p.iterdir() if (c / "meta.json").is_file()))
            else:
                out.append(p)  # reported as a failed recording with its reason
    seen, unique = set(), []
    for p in out:
        r = p.resolve()
        if r not in seen:
            seen.add(r)
            unique.append(p)
    return unique


def _versions() -> dict:
    from importlib import metadata

    import cv2
    import jax

    from occjax import __version__

    def dist(name):
        try:
            return metadata.version(name)
        except metadata.PackageNotFoundError:
            return "?"

    return {
        "occjax": __version__,
        "python": platform.python_version(),
        "jax": jax.__version__,
        "numpy": np.__version__,
        "opencv": cv2.__version__,
        "optimistix": dist("optimistix"),
    }


def run_recording(rec_path: str, out_dir: str, settings: dict, progress=None, stage=None, figures: bool = True) -> dict:
    """One task: fit one recording and store its folder atomically. Returns its summary.

    Never raises for a bad recording: the failure is stored as a summary with ``status: failed``
    and the reason. ``progress(n_frames_done_increment)`` is called as frames are decoded,
    ``stage(text)`` when the work moves on ("decoding", "solving", "figures"). The results are
    stored before the figures are drawn (matplotlib, ~0.4 s per recording): ``figures=False``
    draws none and never imports matplotlib.
    """
    from occjax.io import RecordingError, read_recording
    from occjax.locate import locate_recording

    st = FitSettings(**settings)
    store = RecordingStore(out_dir)
    t0 = time.perf_counter()
    base = {"recording": str(rec_path), "settings_key": st.key(), "input": input_fingerprint(rec_path)}
    try:
        rec = read_recording(rec_path)
        result = locate_recording(rec, st, progress=progress, stage=stage)
        rows = result.table_rows()
        for r in rows:
            r["recording"] = rec.path.name
        summary = {**base, **result.summary(), "status": "ok", "wall_s": time.perf_counter() - t0}
        folder = store.save(rec_path, summary, rows)
        if figures:
            if stage:
                stage("figures")
            _write_figures(folder, rec, rows)
    except (RecordingError, OSError, ValueError) as exc:
        summary = {**base, "status": "failed", "reason": f"{type(exc).__name__}: {exc}", "n_frames": 0}
        store.save(rec_path, summary, [])
    except Exception as exc:  # a bug must not stop the batch either; keep the traceback
        summary = {
            **base,
            "status": "failed",
            "reason": f"{type(exc).__name__}: {exc}",
            "traceback": traceback.format_exc(),
            "n_frames": 0,
        }
        store.save(rec_path, summary, [])
    return summary


def _write_figures(folder: Path, rec, rows: list[dict]) -> None:
    """The recording's figures into its (already stored) result folder, each file atomically."""
    from occjax.fit.figures import recording_figures

    for name, data in recording_figures(rec, rows).items():
        tmp = folder / f".{name}.tmp-{os.getpid()}"
        tmp.write_bytes(data)
        os.replace(tmp, folder / name)


def _count_frames(path: Path) -> int:
    try:
        from occjax.io import read_recording

        return read_recording(path).n_frames
    except Exception:
        return 0


DASK_HINT = "pip install 'occjax[dask]'"


def check_executor(executor: str) -> None:
    """Refuse an unknown executor, or ``dask`` without dask installed, before anything is written."""
    if executor not in ("process", "dask"):
        raise ValueError(f"executor must be 'process' or 'dask', got {executor!r}")
    if executor == "dask":
        try:
            import dask.distributed  # noqa: F401
        except ImportError as exc:
            raise ModuleNotFoundError(
                f"--executor dask needs dask.distributed, which is not installed ({exc}): {DASK_HINT}"
            ) from exc


class _Progress:
    """The run's progress bar: frames decoded, and what is happening now (decoding, solving...)."""

    def __init__(self, total: int, enabled: bool):
        from tqdm import tqdm

        self.bar = tqdm(total=total, unit="frame", disable=not enabled, desc="fit", smoothing=0.1)
        self._solved_once = False

    def frames(self, n: int) -> None:
        self.bar.update(n)

    def stage(self, name: str, text: str) -> None:
        if text == "solving" and not self._solved_once:
            self._solved_once = True
            text = "solving (first solve in this process: loading or compiling the solver)"
        self.bar.set_description_str(f"fit {name}: {text}", refresh=True)

    def for_recording(self, path: Path):
        return self.frames, lambda text: self.stage(path.name, text)

    def write(self, msg: str) -> None:
        self.bar.write(msg)

    def close(self) -> None:
        self.bar.close()


def fit(
    inputs: list[str],
    out_dir: str,
    *,
    jobs: int = 1,
    executor: str = "process",
    scheduler: str | None = None,
    progress: bool = True,
    figures: bool = True,
    **settings,
) -> dict:
    """Fit recordings into ``out_dir``; returns the run summary (also written to summary.json).

    executor: "process" (``jobs`` local processes; 1 = in this process) or "dask" (a
    ``distributed`` cluster at ``scheduler``, or a LocalCluster of ``jobs`` workers when None).
    One run at a time writes to ``out_dir`` (a lock file; a second run raises
    :class:`OutputLockedError`). A recording is skipped when its folder holds a successful result
    with the same settings and input; failed recordings are tried again.
    """
    check_executor(executor)
    st = FitSettings.create(**settings)
    paths = expand_inputs(list(inputs))
    if not paths:
        raise ValueError("no recordings given")
    out = Path(out_dir)
    store = RecordingStore(out)
    with store.lock():
        store.clean_partial()
        return _fit_locked(paths, out, store, st, jobs, executor, scheduler, progress, figures)


def _fit_locked(paths, out, store, st, jobs, executor, scheduler, progress, figures=True) -> dict:
    started = time.time()
    todo, skipped = [], []
    for p in paths:
        (skipped if store.done(p, st.key()) else todo).append(p)
    counts = {p: _count_frames(p) for p in todo}
    manifest = {
        "format": "occjax-fit-run/1",
        "inputs": [input_fingerprint(p) for p in paths],
        "settings": asdict(st),
        "settings_key": st.key(),
        "versions": _versions(),
        "executor": executor,
        "jobs": jobs,
        "started_unix": started,
        "skipped_already_done": [str(p) for p in skipped],
    }
    write_json_atomic(out / "manifest.json", manifest)
    bar = _Progress(sum(counts.values()), progress)
    if skipped:
        bar.write(f"skipping {len(skipped)} recording(s) already done in {out}")
    sdict = asdict(st)
    try:
        if executor == "dask":
            _run_dask(todo, out, sdict, jobs, scheduler, bar, counts, figures)
        elif jobs <= 1:
            if todo:
                from occjax import compiled

                compiled.prefetch()  # the stored programs load while the first recording is decoded
            for p in todo:
                run_recording(str(p), str(out), sdict, *bar.for_recording(p), figures=figures)
        else:
            ctx = mp.get_context("spawn")  # JAX is not fork-safe
            cores = worker_cores(jobs)
            queue = ctx.Queue()
            for c in cores:
                queue.put(c)
            with cf.ProcessPoolExecutor(
                max_workers=jobs, mp_context=ctx, initializer=_pin_worker, initargs=(queue,)
            ) as pool:
                futs = {pool.submit(run_recording, str(p), str(out), sdict, figures=figures): p for p in todo}
                bar.stage(f"{len(todo)} recording(s)", f"decoding and solving in {min(jobs, len(todo))} processes")
                for f in cf.as_completed(futs):
                    f.result()
                    bar.frames(counts[futs[f]])
        bar.stage(out.name, "run summary and figures")
    finally:
        bar.close()
    summary = rebuild_run_summary(out, paths, st.key(), figures=figures)
    manifest["finished_unix"] = time.time()
    manifest["wall_s"] = manifest["finished_unix"] - started
    write_json_atomic(out / "manifest.json", manifest)
    return summary


def worker_cores(jobs: int) -> list[set[int] | None]:
    """The CPU set of each of ``jobs`` worker processes: one usable core each while there are
    enough (a worker then runs its decoder, reader and XLA on that core, so ``jobs`` workers do
    not contend for the same cores: XLA sizes its thread pool by the cores it may use); None
    (the OS schedules) when there are fewer cores than workers or affinity is not supported."""
    if not hasattr(os, "sched_getaffinity"):
        return [None] * jobs
    usable = sorted(os.sched_getaffinity(0))
    if len(usable) < jobs:
        return [None] * jobs
    return [{usable[k]} for k in range(jobs)]


def _pin_worker(queue) -> None:
    """Process-pool initializer (before JAX is imported): take a CPU set from ``queue`` and run on
    it, with OpenMP / BLAS single-threaded when it is one core."""
    try:
        cores = queue.get(timeout=10)
    except Exception:  # no core for this worker: leave it to the OS
        return
    if cores:
        os.sched_setaffinity(0, cores)
        if len(cores) == 1:
            for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
                os.environ.setdefault(var, "1")
    from occjax import compiled

    compiled.prefetch()  # (after the pinning: JAX is imported here)


def _run_dask(todo, out, sdict, jobs, scheduler, bar, counts, figures=True):
    from dask.distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler is None:
        cluster = LocalCluster(
            n_workers=max(1, jobs), threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
        )
        client = Client(cluster)
    else:
        client = Client(scheduler)
    try:
        futs = {client.submit(run_recording, str(p), str(out), sdict, figures=figures, pure=False): p for p in todo}
        bar.stage(f"{len(todo)} recording(s)", "decoding and solving on the Dask cluster")
        for f in as_completed(list(futs)):
            f.result()
            bar.frames(counts[futs[f]])
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def rebuild_run_summary(out: Path, paths: list[Path], settings_key: str, figures: bool = True) -> dict:
    """Run summary and the run-wide frames.csv from the per-recording folders (deterministic), then
    the run figures (none with ``figures=False``: the earlier runs' are removed, they describe
    other results)."""
    from occjax.locate import error_stats

    store = RecordingStore(out)
    recs, all_rows = [], []
    for p in paths:
        folder = store.folder(p)
        s = json.loads((folder / "summary.json").read_text())
        recs.append({k: v for k, v in s.items() if k not in ("traceback", "wall_s", "timing")})
        if (folder / "frames.csv").is_file():
            all_rows.extend(read_frames_csv(folder / "frames.csv"))
    errors = np.array([float(r["error_m"]) for r in all_rows if r.get("error_m") not in ("", None)])
    n_ok = sum(r["status"] == "ok" for r in all_rows)
    summary = {
        "format": "occjax-fit-summary/1",
        "settings_key": settings_key,
        "recordings": recs,
        "n_recordings": len(paths),
        "n_failed_recordings": sum(r["status"] == "failed" for r in recs),
        "n_frames": len(all_rows),
        "n_frames_ok": n_ok,
        "error_m": error_stats(errors),
    }
    write_json_atomic(out / "summary.json", summary)
    write_tables(out, "frames", all_rows)
    drawn = {}
    if figures:
        from occjax.fit.figures import run_figures

        drawn = run_figures(all_rows, out)
    fig_dir = out / "figures"
    if fig_dir.is_dir():  # a figure an earlier run made (other settings, other inputs) must not stay
        for old in fig_dir.glob("*.png"):
            if old.name not in drawn:
                old.unlink()
    for name, data in drawn.items():
        fig_dir.mkdir(exist_ok=True)
        (fig_dir / name).write_bytes(data)
    return summary

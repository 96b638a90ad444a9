"""Loss-free result storage for batch fits: one folder per recording, written atomically.

Layout of a run folder::

    OUT/manifest.json               inputs, versions, settings, timings of the last invocation
    OUT/summary.json                the run summary (rebuilt from the per-recording summaries)
    OUT/frames.csv                  all per-frame rows of all recordings (rebuilt likewise)
    OUT/recordings/<key>/summary.json   per recording: status, error stats, settings fingerprint
    OUT/recordings/<key>/frames.csv     per-frame results
    OUT/recordings/<key>/frames.npz     the same as arrays
    OUT/**/frames.parquet           the per-frame tables again, typed, when pyarrow is installed
    OUT/figures/*.png               error CDF, trajectory over the LED map, residuals
    OUT/.lock                       held (flock) by the run writing to OUT

A recording's folder appears only complete (temporary sibling + rename), so after a crash or
``kill -9`` the folder is either absent (redo it) or complete (skip it).
"""

from __future__ import annotations

import contextlib
import csv
import fcntl
import hashlib
import io
import json
import os
import socket
from pathlib import Path

import numpy as np

from occjax.atomic import atomic_directory, remove_partials, write_text_atomic

FRAME_COLUMNS = (
    "recording",
    "frame",
    "t_s",
    "status",
    "x_m",
    "y_m",
    "z_m",
    "focal_px",
    "sigma_x_m",
    "sigma_y_m",
    "sigma_z_m",
    "cov_xy_m2",
    "cov_xz_m2",
    "cov_yz_m2",
    "roll_rad",
    "pitch_rad",
    "yaw_rad",
    "rvec_x",
    "rvec_y",
    "rvec_z",
    "tvec_x_m",
    "tvec_y_m",
    "tvec_z_m",
    "n_leds",
    "leds",
    "rms_px",
    "error_m",
    "chi2",
    "dof",
    "p_value",
    "sigma_scale",
    "status_reason",
    "rejected_leds",
    "rejected_priors",
)
"""One row per frame (occjax.locate.LocateResult.table_rows; docs/fit.md names each)."""

TEXT_COLUMNS = ("recording", "status", "leds", "status_reason", "rejected_leds", "rejected_priors")
INT_COLUMNS = ("frame", "n_leds")


class OutputLockedError(OSError):
    """Another run is writing to the same output folder."""


def recording_key(path: str | os.PathLike) -> str:
    """Stable folder name for a recording: its base name plus a hash of its absolute path."""
    p = Path(path).resolve()
    digest = hashlib.sha1(str(p).encode()).hexdigest()[:8]
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in p.name)[:60]
    return f"{safe}-{digest}"


def input_fingerprint(path: str | os.PathLike) -> dict:
    """What identifies the input: meta.json content hash and the frame folder's listing size."""
    p = Path(path)
    meta = p / "meta.json"
    h = hashlib.sha1(meta.read_bytes()).hexdigest() if meta.is_file() else None
    return {"path": str(p.resolve()), "meta_sha1": h}


def write_json_atomic(path: Path, obj) -> None:
    write_text_atomic(path, json.dumps(obj, indent=1, sort_keys=True, default=_default) + "\n")


def _default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(type(o).__name__)


def rows_to_csv(rows: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=FRAME_COLUMNS, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: _fmt(r.get(k)) for k in FRAME_COLUMNS})
    return buf.getvalue()


def _fmt(v):
    if v is None:
        return ""
    if isinstance(v, float | np.floating):
        return "" if not np.isfinite(v) else f"{float(v):.9g}"
    if isinstance(v, list | tuple):
        return ";".join(str(x) for x in v)
    return str(v)


def read_frames_csv(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def rows_to_arrays(rows: list[dict]) -> dict[str, np.ndarray]:
    """Columns as arrays: ``frame`` and ``n_leds`` int64, text as str, the rest float64 (NaN = empty)."""
    out = {}
    for k in FRAME_COLUMNS:
        if k in INT_COLUMNS:
            out[k] = np.array([int(r[k]) for r in rows], dtype=np.int64)
        elif k not in TEXT_COLUMNS:
            out[k] = np.array([_float(r.get(k)) for r in rows], dtype=float)
    out["status"] = np.array([str(r.get("status")) for r in rows])
    return out


def _float(v) -> float:
    return np.nan if v is None or v == "" else float(v)


def _parquet_table(rows: list[dict]):
    """The rows as a typed pyarrow Table (nulls where empty), or None without pyarrow."""
    try:
        import pyarrow as pa
    except ImportError:
        return None
    cols = {}
    for k in FRAME_COLUMNS:
        vals = [r.get(k) for r in rows]
        if k in INT_COLUMNS:
            cols[k] = pa.array([int(v) for v in vals], pa.int64())
        elif k in TEXT_COLUMNS:
            cols[k] = pa.array([None if v is None else _fmt(v) for v in vals], pa.string())
        else:
            cols[k] = pa.array(
                [None if v in (None, "") or not np.isfinite(float(v)) else float(v) for v in vals], pa.float64()
            )
    return pa.table(cols)


def write_tables(folder: Path, stem: str, rows: list[dict]) -> None:
    """``stem.csv`` and, when pyarrow is installed, ``stem.parquet`` (each written atomically)."""
    write_text_atomic(folder / f"{stem}.csv", rows_to_csv(rows))
    table = _parquet_table(rows)
    if table is not None:
        import pyarrow.parquet as pq

        tmp = folder / f".{stem}.parquet.tmp-{os.getpid()}"
        pq.write_table(table, tmp)
        os.replace(tmp, folder / f"{stem}.parquet")


class RecordingStore:
    """Atomic per-recording result folders under ``OUT/recordings``."""

    def __init__(self, out_dir: str | os.PathLike):
        self.out = Path(out_dir)
        self.root = self.out / "recordings"
        self.root.mkdir(parents=True, exist_ok=True)

    def folder(self, rec_path) -> Path:
        return self.root / recording_key(rec_path)

    def done(self, rec_path, settings_key: str) -> dict | None:
        """The stored summary if this recording was finished with the same settings and input."""
        s = self.folder(rec_path) / "summary.json"
        if not s.is_file():
            return None
        try:
            summary = json.loads(s.read_text())
        except (OSError, json.JSONDecodeError):
            return None
        same_input = summary.get("input") == input_fingerprint(rec_path)
        ok = summary.get("status") == "ok"  # a failure may be passing (a file briefly absent): retry it
        return summary if ok and summary.get("settings_key") == settings_key and same_input else None

    def save(self, rec_path, summary: dict, rows: list[dict], figures: dict[str, bytes] | None = None) -> Path:
        final = self.folder(rec_path)
        with atomic_directory(final) as tmp:
            write_tables(tmp, "frames", rows)
            np.savez_compressed(tmp / "frames.npz", **rows_to_arrays(rows))
            for name, data in (figures or {}).items():
                (tmp / name).write_bytes(data)
            (tmp / "summary.json").write_text(json.dumps(summary, indent=1, sort_keys=True, default=_default) + "\n")
        return final

    @contextlib.contextmanager
    def lock(self):
        """Hold ``OUT/.lock`` (an exclusive ``flock``) for a run; raise :class:`OutputLockedError` if held."""
        path = self.out / ".lock"
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.pread(fd, 200, 0).decode(errors="replace").strip() or "?"
                raise OutputLockedError(
                    f"{self.out} is being written by another occjax fit ({holder}); wait for it or choose another --out"
                ) from None
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"pid {os.getpid()} on {socket.gethostname()}\n".encode(), 0)
            yield
        finally:
            os.close(fd)  # releases the lock

    def clean_partial(self) -> int:
        """Remove temporary folders left by a killed run; returns how many."""
        return remove_partials(self.root)

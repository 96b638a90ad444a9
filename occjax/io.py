"""Recordings on disk: read with validation, write atomically. Format: ``docs/recording-format.md``.

A recording is a directory holding ``meta.json``, the frames (image files or one video),
optionally ``imu.csv`` and ``truth.csv``, and any extra files. The reader fails with
:class:`RecordingError` naming the file and the field at fault; frames are read one at a time
(never all loaded), and a frame that is missing or unreadable raises :class:`FrameError` naming it.
"""

from __future__ import annotations

import collections
import concurrent.futures as cf
import csv
import io as _io
import itertools
import json
import math
import os
import shutil
from collections.abc import Iterable, Iterator
from pathlib import Path

import cv2
import numpy as np

from occjax.atomic import atomic_directory
from occjax.modulation import SCHEMES as MODULATION_SCHEMES
from occjax.modulation import scheme_from_meta

FORMAT = "occjax-recording/1"
FRAME_FORMATS = ("png", "jpg", "npy")
# PNG frames: zlib level 3 without row filters. On the simulator's noisy 600x800 frames this
# reads 36 % faster than OpenCV's default (2.1 vs 3.3 ms) for 5 % more bytes, where filtering
# only costs decoding time (benchmarks/bench_io.py, benchmarks/results/io.json).
PNG_PARAMS: list[int] = (
    [cv2.IMWRITE_PNG_COMPRESSION, 3, cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_NONE]
    if hasattr(cv2, "IMWRITE_PNG_FILTER")  # OpenCV >= 4.11
    else []
)
SCHEMES = tuple(MODULATION_SCHEMES)
IMU_COLUMNS = ("frame", "t_s", "roll_rad", "pitch_rad", "yaw_rad", "wx_rad_s", "wy_rad_s", "wz_rad_s")
TRUTH_COLUMNS = ("frame", "x_m", "y_m", "z_m", "roll_rad", "pitch_rad", "yaw_rad")
_REQUIRED = {"imu.csv": 4, "truth.csv": 4}  # the first N columns of each are required


class RecordingError(ValueError):
    """A recording is malformed; the message names the file and the field."""


class FrameError(RecordingError):
    """One frame is missing or unreadable; ``name`` is its file (or ``video:<i>``)."""

    def __init__(self, name: str, reason: str):
        super().__init__(f"frame {name}: {reason}")
        self.name = name
        self.reason = reason


def _fail(path: Path, field: str, msg: str):
    raise RecordingError(f"{path}: field '{field}': {msg}")


def _number(meta_path, field, value, *, positive=False, integer=False, allow_none=True):
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float):
        _fail(meta_path, field, f"expected a number, got {type(value).__name__} {value!r}")
    if not math.isfinite(value):
        _fail(meta_path, field, f"must be finite, got {value!r}")
    if integer and int(value) != value:
        _fail(meta_path, field, f"expected an integer, got {value!r}")
    if positive and value <= 0:
        _fail(meta_path, field, f"must be positive, got {value!r}")
    return int(value) if integer else float(value)


def _read_csv(path: Path, columns: tuple[str, ...], n_required: int) -> np.ndarray:
    """CSV with a header -> structured float array; optional columns absent -> NaN."""
    try:
        text = path.read_text()
    except OSError as exc:
        raise RecordingError(f"{path}: cannot read: {exc}") from exc
    rows = list(csv.reader(_io.StringIO(text)))
    if not rows:
        raise RecordingError(f"{path}: empty file (expected a header {','.join(columns)})")
    header = [h.strip() for h in rows[0]]
    missing = [c for c in columns[:n_required] if c not in header]
    if missing:
        raise RecordingError(f"{path}: missing column(s) {missing} (header is {header})")
    out = np.full(len(rows) - 1, np.nan, dtype=[(c, "f8") for c in columns])
    for r, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise RecordingError(f"{path}: line {r}: {len(row)} values for {len(header)} columns")
        for c in columns:
            if c not in header:
                continue
            raw = row[header.index(c)].strip()
            try:
                v = float(raw)
            except ValueError:
                raise RecordingError(f"{path}: line {r}, column '{c}': not a number: {raw!r}") from None
            if not math.isfinite(v):
                raise RecordingError(f"{path}: line {r}, column '{c}': {raw!r} is not finite")
            out[c][r - 2] = v
    if out.size and np.any(out["frame"] != np.round(out["frame"])):
        raise RecordingError(f"{path}: column 'frame' must hold integers")
    frames, counts = np.unique(out["frame"], return_counts=True)
    if np.any(counts > 1):
        f = frames[counts > 1][0]
        lines = (np.flatnonzero(out["frame"] == f)[:3] + 2).tolist()  # +2: header line, 1-based
        raise RecordingError(
            f"{path}: frame {int(f)} appears {int(counts[counts > 1][0])} times (lines {lines}); "
            "each frame needs exactly one row"
        )
    return out


class Recording:
    """A validated recording. See the module docstring and ``docs/recording-format.md``.

    Attributes (all read from ``meta.json`` and the CSV files, validated on opening):
        path: the recording folder (Path); meta: ``meta.json`` as a dict.
        width, height: frame size (px). n_frames (property), frame_names(), read_frame(i),
            iter_frames(): the frames, read one at a time.
        camera: dict with fx, fy, cx, cy (px; None when unknown: fy defaults to fx) and the
            radial distortion k1, k2 (0 when absent).
        row_time_s, exposure_s, fps: rolling-shutter line time (s), exposure (s), frame rate (Hz);
            None when unknown. readout_axis: "rows" or "cols" (the direction of the read-out).
        scheme: the scheme's name ("2fsook", "tone", "nrz"); modulation: the scheme itself
            (:class:`occjax.modulation.ModulationScheme`); line_code: the
            :class:`occjax.protocol.LineCode` (2fsook, else None).
        leds: [{"id", "position_m" (3,) ndarray, "diameter_m", "tone_hz"}]; led_positions():
            {id: position_m}.
        imu: structured array (one row per frame with an IMU sample) with fields frame, t_s,
            roll_rad, pitch_rad, yaw_rad, wx_rad_s, wy_rad_s, wz_rad_s (NaN where a column is absent), or None without
            ``imu.csv``. Attitude convention: R_wc = Rz(yaw) Ry(pitch) Rx(roll), see occjax.geometry.rotation.
        truth: structured array with fields frame, x_m, y_m, z_m, roll_rad, pitch_rad, yaw_rad
            (the camera's true pose, simulated recordings), or None without ``truth.csv``.
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        meta_path = self.path / "meta.json"
        if not self.path.is_dir():
            raise RecordingError(f"{self.path}: not a recording directory")
        if not meta_path.is_file():
            raise RecordingError(f"{meta_path}: missing (a recording needs meta.json)")
        try:
            meta = json.loads(meta_path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise RecordingError(f"{meta_path}: not valid JSON: {exc}") from exc
        if not isinstance(meta, dict):
            _fail(meta_path, "<root>", "must be a JSON object")
        self.meta = meta
        self._meta_path = meta_path
        self._validate()

    # -- validation -------------------------------------------------------------------------
    def _validate(self):
        m, p = self.meta, self._meta_path
        if "format" not in m:
            _fail(p, "format", f"missing (expected {FORMAT!r})")
        if m["format"] != FORMAT:
            _fail(p, "format", f"unknown format version {m['format']!r} (this reader knows {FORMAT!r})")
        cam = m.get("camera")
        if not isinstance(cam, dict):
            _fail(p, "camera", "missing or not an object")
        self.width = _number(p, "camera.width", cam.get("width"), positive=True, integer=True, allow_none=False)
        self.height = _number(p, "camera.height", cam.get("height"), positive=True, integer=True, allow_none=False)
        self.camera = {
            k: _number(p, f"camera.{k}", cam.get(k), positive=k in ("fx", "fy")) for k in ("fx", "fy", "cx", "cy")
        }
        for k in ("k1", "k2", "p1", "p2", "k3"):  # OpenCV radial-tangential distortion, default 0
            self.camera[k] = _number(p, f"camera.{k}", cam.get(k, 0.0)) or 0.0
        if self.camera["fx"] is not None and self.camera["fy"] is None:
            self.camera["fy"] = self.camera["fx"]
        src = {**m, **cam}  # row_time_s etc. may sit at top level or inside camera
        self.row_time_s = _number(p, "row_time_s", src.get("row_time_s"), positive=True)
        self.exposure_s = _number(p, "exposure_s", src.get("exposure_s"), positive=True)
        self.fps = _number(p, "fps", src.get("fps"), positive=True)
        self.readout_axis = src.get("readout_axis", "rows")
        if self.readout_axis not in ("rows", "cols"):
            _fail(p, "readout_axis", f"must be 'rows' or 'cols', got {self.readout_axis!r}")

        mod = m.get("modulation")
        if not isinstance(mod, dict):
            _fail(p, "modulation", "missing or not an object")
        self.scheme = mod.get("scheme")
        if self.scheme not in SCHEMES:
            _fail(p, "modulation.scheme", f"must be one of {SCHEMES}, got {self.scheme!r}")

        leds = m.get("leds")
        if not isinstance(leds, list) or not leds:
            _fail(p, "leds", "missing, empty or not a list")
        self.leds = []
        seen = set()
        for k, led in enumerate(leds):
            f = f"leds[{k}]"
            if not isinstance(led, dict):
                _fail(p, f, "must be an object")
            led_id = _number(p, f"{f}.id", led.get("id"), integer=True, allow_none=False)
            if led_id < 0:
                _fail(p, f"{f}.id", f"must be >= 0, got {led_id}")
            if led_id in seen:
                _fail(p, f"{f}.id", f"duplicate LED id {led_id}")
            seen.add(led_id)
            pos = led.get("position_m")
            if not (isinstance(pos, list) and len(pos) == 3):
                _fail(p, f"{f}.position_m", f"expected [x, y, z] in metres, got {pos!r}")
            pos = np.array([_number(p, f"{f}.position_m[{j}]", v, allow_none=False) for j, v in enumerate(pos)])
            diameter = _number(p, f"{f}.diameter_m", led.get("diameter_m"), positive=True)
            tone = _number(p, f"{f}.tone_hz", led.get("tone_hz"), positive=True)
            self.leds.append({"id": led_id, "position_m": pos, "diameter_m": diameter, "tone_hz": tone})
        # the scheme's own parameters (and the LED fields it needs), then the IDs it can send
        self.modulation = scheme_from_meta(mod, self.leds, lambda field, msg: _fail(p, field, msg))
        self.line_code = getattr(self.modulation, "code", None)  # 2FSOOK's line code
        for k, led in enumerate(self.leds):
            why = self.modulation.check_id(led["id"])
            if why:
                _fail(p, f"leds[{k}].id", why)

        self._resolve_frames()
        self.imu = self._optional_csv("imu.csv", IMU_COLUMNS)
        self.truth = self._optional_csv("truth.csv", TRUTH_COLUMNS)

    def _resolve_frames(self):
        p, fr = self._meta_path, self.meta.get("frames")
        self._video = None
        self._stack = None
        if isinstance(fr, list):
            if not all(isinstance(n, str) and n for n in fr):
                _fail(p, "frames", "a list of frames must hold file names (strings)")
            self._names = list(fr)
        elif isinstance(fr, dict) and "pattern" in fr:
            count = _number(p, "frames.count", fr.get("count"), integer=True, allow_none=False)
            if count < 0:
                _fail(p, "frames.count", "must be >= 0")
            pattern = fr["pattern"]
            if not isinstance(pattern, str):
                _fail(p, "frames.pattern", "must be a string like 'frames/%06d.png'")
            start = _number(p, "frames.start", fr.get("start", 0), integer=True, allow_none=False)
            try:
                self._names = [pattern % (start + i) for i in range(count)]
            except (TypeError, ValueError) as exc:
                _fail(p, "frames.pattern", f"{pattern!r} is not a printf pattern with one integer: {exc}")
        elif isinstance(fr, dict) and "npy" in fr:
            self._stack = _open_stack(self.path, fr["npy"], self.width, self.height, p)
            self._names = [f"npy:{i}" for i in range(self._stack.shape[0])]
        elif isinstance(fr, dict) and "video" in fr:
            video = self.path / str(fr["video"])
            if not video.is_file():
                _fail(p, "frames.video", f"video file {video} not found")
            cap = cv2.VideoCapture(str(video))
            if not cap.isOpened():
                _fail(p, "frames.video", f"OpenCV cannot open {video}")
            n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
            cap.release()
            self._video = video
            self._names = [f"video:{i}" for i in range(n)]
        else:
            _fail(p, "frames", "missing; expected a list of names, {'pattern', 'count'}, {'npy'} or {'video'}")

    def _optional_csv(self, name, columns):
        path = self.path / name
        if not path.exists():
            return None
        return _read_csv(path, columns, _REQUIRED[name])

    # -- access -----------------------------------------------------------------------------
    @property
    def n_frames(self) -> int:
        return len(self._names)

    def frame_names(self) -> list[str]:
        return list(self._names)

    def led_positions(self) -> dict[int, np.ndarray]:
        return {led["id"]: led["position_m"] for led in self.leds}

    def extra_path(self, name: str) -> Path:
        return self.path / name

    def frame_times(self) -> tuple[np.ndarray | None, str]:
        """Capture time of every frame, (n_frames,) s from the first frame, and its source:
        ``frame_times.csv`` (written by occjax import), else imu.csv ``t_s`` when it covers every
        frame, else index / fps; (None, "unknown") when none is known."""
        path = self.path / "frame_times.csv"
        if path.is_file():
            tab = _read_csv(path, ("frame", "t_s"), 2)
            t = np.full(self.n_frames, np.nan)
            k = tab["frame"].astype(int)
            if k.size and (k.min() < 0 or k.max() >= self.n_frames):
                raise RecordingError(f"{path}: frame numbers outside 0..{self.n_frames - 1}")
            t[k] = tab["t_s"]
            return t, "frame_times.csv"
        if self.imu is not None and np.isfinite(self.imu["t_s"]).all():
            t = np.full(self.n_frames, np.nan)
            k = self.imu["frame"].astype(int)
            ok = (k >= 0) & (k < self.n_frames)
            t[k[ok]] = self.imu["t_s"][ok]
            if np.isfinite(t).all():
                return t, "imu.csv t_s"
        if self.fps:
            return np.arange(self.n_frames) / self.fps, "frame index / fps"
        return None, "unknown"

    def read_frame(self, i: int) -> np.ndarray:
        """Frame ``i`` as stored: (H, W) or (H, W, 3) uint8/uint16 (colour in BGR, OpenCV order)."""
        if not 0 <= i < self.n_frames:
            raise IndexError(f"frame index {i} out of range 0..{self.n_frames - 1}")
        if self._video is not None:
            img = next(self._iter_video(start=i, stop=i + 1))[1]
            if isinstance(img, FrameError):
                raise img
            return img
        if self._stack is not None:
            return np.array(self._stack[i])  # a copy: the memory map is read-only
        name = self._names[i]
        path = self.path / name
        if not path.is_file():
            raise FrameError(name, f"file {path} not found")
        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise FrameError(name, f"OpenCV cannot decode {path} (corrupt or not an image)")
        return self._check_shape(name, img)

    def _check_shape(self, name, img):
        if img.ndim == 3 and img.shape[2] == 4:
            img = img[..., :3]
        if img.shape[:2] != (self.height, self.width):
            raise FrameError(name, f"size {img.shape[1]}x{img.shape[0]} differs from camera {self.width}x{self.height}")
        return img

    def _iter_video(self, start=0, stop=None):
        cap = cv2.VideoCapture(str(self._video))
        try:
            if start:
                cap.set(cv2.CAP_PROP_POS_FRAMES, start)
            i = start
            stop = self.n_frames if stop is None else stop
            while i < stop:
                ok, img = cap.read()
                name = self._names[i]
                if not ok:
                    yield i, FrameError(name, f"cannot read frame {i} of {self._video}")
                else:
                    try:
                        yield i, self._check_shape(name, img)
                    except FrameError as exc:
                        yield i, exc
                i += 1
        finally:
            cap.release()

    def _read_or_error(self, i):
        try:
            return i, self.read_frame(i)
        except FrameError as exc:
            return i, exc

    def iter_frames(self, workers: int | None = None) -> Iterator[tuple[int, np.ndarray | FrameError]]:
        """Stream ``(index, image)`` in order; a bad frame yields ``(index, FrameError)`` instead of raising.

        Image files and video frames are read and decoded by ``workers`` background threads
        (OpenCV releases the GIL while it decodes), at most ``2 * workers + 2`` frames ahead, so
        reading overlaps with whatever the caller does with each frame. ``workers``: default
        :func:`default_read_workers`; 0 reads in the calling thread. ``.npy`` stacks are
        memory-mapped and read in the calling thread.
        """
        workers = default_read_workers() if workers is None else int(workers)
        if self._stack is not None or workers <= 0:
            if self._video is not None:
                yield from self._iter_video()
            else:
                for i in range(self.n_frames):
                    yield self._read_or_error(i)
            return
        if self._video is not None:  # one reader: a single worker runs the next() calls in order
            video = self._iter_video()
            try:
                with cf.ThreadPoolExecutor(max_workers=1, thread_name_prefix="occjax-read") as pool:
                    yield from _prefetched(
                        (pool.submit(next, video, _DONE) for _ in itertools.count()), 2 * workers + 2
                    )
            finally:
                video.close()
            return
        with cf.ThreadPoolExecutor(max_workers=workers, thread_name_prefix="occjax-read") as pool:
            yield from _prefetched((pool.submit(self._read_or_error, i) for i in range(self.n_frames)), 2 * workers + 2)

    def __repr__(self):
        return (
            f"Recording({str(self.path)!r}, {self.width}x{self.height}, {self.n_frames} frames, {len(self.leds)} LEDs)"
        )


def default_read_workers() -> int:
    """Background frame readers: ``$OCCJAX_READ_WORKERS`` if set, else 1 on 2-3 usable cores, 2 on
    more, 0 (read in the calling thread) on one.

    On a 600x800 PNG a read costs about 1.5x a decode, so one reader keeps one decoding core
    busy; more readers than cores only contend (``benchmarks/bench_io.py``)."""
    env = os.environ.get("OCCJAX_READ_WORKERS")
    if env:
        return max(0, int(env))
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return 0 if cores <= 1 else (1 if cores < 4 else 2)  # one usable core: a reader only contends


_DONE = object()


def _prefetched(futures, depth: int):
    """Results of ``futures`` (an iterator of Future) in order, keeping ``depth`` of them in flight."""
    pending: collections.deque = collections.deque()
    it = iter(futures)
    try:
        for fut in it:
            pending.append(fut)
            if len(pending) >= depth:
                item = pending.popleft().result()
                if item is _DONE:
                    return
                yield item
        while pending:
            item = pending.popleft().result()
            if item is _DONE:
                return
            yield item
    finally:
        for fut in pending:
            fut.cancel()
        close = getattr(it, "close", None)
        if close is not None:
            close()


def _open_stack(root: Path, name, width: int, height: int, meta_path: Path) -> np.ndarray:
    """The memory-mapped ``(N, H, W)`` or ``(N, H, W, 3)`` uint8/uint16 frame stack of ``frames.npy``."""
    if not isinstance(name, str) or not name:
        _fail(meta_path, "frames.npy", f"must be a file name, got {name!r}")
    path = root / name
    if not path.is_file():
        _fail(meta_path, "frames.npy", f"frame stack {path} not found")
    try:
        stack = np.load(path, mmap_mode="r", allow_pickle=False)
    except (OSError, ValueError) as exc:  # bad magic or header, or shorter than its header says
        _fail(meta_path, "frames.npy", f"{path} is not a readable .npy array: {exc}")
    if not isinstance(stack, np.memmap):
        _fail(meta_path, "frames.npy", f"{path} must hold one array (not an archive or an object array)")
    if stack.dtype.newbyteorder("=") not in (np.dtype(np.uint8), np.dtype(np.uint16)) or stack.dtype.hasobject:
        _fail(meta_path, "frames.npy", f"{path}: dtype {stack.dtype}, expected uint8 or uint16")
    ok_shape = stack.ndim == 3 or (stack.ndim == 4 and stack.shape[3] == 3)
    if not ok_shape or stack.shape[1:3] != (height, width):
        _fail(
            meta_path,
            "frames.npy",
            f"{path}: shape {stack.shape}, expected (frames, {height}, {width}) or (frames, {height}, {width}, 3)",
        )
    if stack.dtype.byteorder not in ("=", "|") and stack.dtype.byteorder != np.dtype(stack.dtype.type).byteorder:
        stack = stack.astype(stack.dtype.newbyteorder("="))  # rare: a big-endian uint16 stack (copied)
    return stack


def read_recording(path: str | os.PathLike) -> Recording:
    """Open and validate a recording directory."""
    return Recording(path)


def _csv_text(table, columns) -> str:
    if isinstance(table, dict):
        cols = [c for c in columns if c in table] + [c for c in table if c not in columns]
        data = {c: np.asarray(table[c]) for c in cols}
    else:
        cols = list(table.dtype.names)
        data = {c: table[c] for c in cols}
    n = len(next(iter(data.values())))
    lines = [",".join(cols)]
    for r in range(n):
        vals = []
        for c in cols:
            v = data[c][r]
            if np.isnan(v):
                raise ValueError(f"column '{c}' row {r} is NaN: leave the column out instead")
            vals.append(str(int(v)) if c == "frame" else repr(float(v)))
        lines.append(",".join(vals))
    return "\n".join(lines) + "\n"


def write_recording(
    path: str | os.PathLike,
    meta: dict,
    frames: Iterable[np.ndarray] | None = None,
    *,
    frame_files: Iterable[str | os.PathLike] | None = None,
    video: str | os.PathLike | None = None,
    frame_format: str = "png",
    jpeg_quality: int = 95,
    imu=None,
    truth=None,
    extra_files: dict[str, bytes | str] | None = None,
    overwrite: bool = False,
) -> Path:
    """Write a recording atomically: everything goes to a temporary sibling, then one rename.

    frames: iterable of (H, W) or (H, W, 3) uint8/uint16 arrays, streamed to ``frames/%06d.<ext>``
    (``frame_format`` "png" or "jpg") or to one memory-mappable stack ``frames.npy`` ("npy");
    or frame_files: image files copied byte for byte (no re-encoding) to ``frames/%06d<suffix>``;
    or video: one video file copied to ``video<suffix>`` (``{"video": ...}`` frames).
    imu, truth: structured arrays or dicts of columns (``frame`` first). Returns the final path.
    A crash leaves at most a ``.<name>.tmp-*`` directory, never a half recording under ``path``.
    """
    path = Path(path)
    if frame_format not in FRAME_FORMATS:
        raise ValueError(f"frame_format must be one of {FRAME_FORMATS}, got {frame_format!r}")
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists (pass overwrite=True to replace it)")
    if sum(x is not None for x in (frames, frame_files, video)) != 1:
        raise ValueError("give exactly one of frames (arrays), frame_files (paths) or video (a path)")
    with atomic_directory(path) as tmp:
        meta = dict(meta)
        meta["format"] = FORMAT
        if video is not None:
            name = "video" + Path(video).suffix.lower()
            shutil.copyfile(video, tmp / name)
            meta["frames"] = {"video": name}
        elif frame_files is not None:
            (tmp / "frames").mkdir()
            names = []
            for k, src in enumerate(frame_files):
                names.append(f"frames/{k:06d}{Path(src).suffix.lower()}")
                shutil.copyfile(src, tmp / names[-1])
            meta["frames"] = names
        elif frame_format == "npy":
            count = _write_stack(tmp / "frames.npy", frames)
            meta["frames"] = {"npy": "frames.npy"}
        else:
            (tmp / "frames").mkdir()
            params = [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)] if frame_format == "jpg" else PNG_PARAMS
            count = 0
            for img in frames:
                img = _checked_frame(count, img)
                if not cv2.imwrite(str(tmp / "frames" / f"{count:06d}.{frame_format}"), img, params):
                    raise OSError(f"frame {count}: OpenCV could not write it")
                count += 1
            meta["frames"] = {"pattern": f"frames/%06d.{frame_format}", "count": count}
        (tmp / "meta.json").write_text(json.dumps(meta, indent=1, default=_json_default) + "\n")
        if imu is not None:
            (tmp / "imu.csv").write_text(_csv_text(imu, IMU_COLUMNS))
        if truth is not None:
            (tmp / "truth.csv").write_text(_csv_text(truth, TRUTH_COLUMNS))
        for name, content in (extra_files or {}).items():
            target = tmp / name
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(content if isinstance(content, bytes) else content.encode())
        Recording(tmp)  # validate what we wrote before it becomes visible
    return path


def _checked_frame(k: int, img) -> np.ndarray:
    img = np.asarray(img)
    if img.dtype not in (np.uint8, np.uint16):
        raise ValueError(f"frame {k}: dtype {img.dtype}, expected uint8 or uint16")
    return img


def _write_stack(path: Path, frames: Iterable[np.ndarray]) -> int:
    """Stream frames into one ``.npy`` array (N, H, W[, 3]); the header is rewritten with N at the end."""
    count, first = 0, None
    with open(path, "wb") as f:
        for img in frames:
            img = np.ascontiguousarray(_checked_frame(count, img))
            if first is None:
                first = img
                f.write(_npy_header(img, 10**12))  # room for any count; rewritten below
            elif img.shape != first.shape or img.dtype != first.dtype:
                raise ValueError(
                    f"frame {count}: {img.shape} {img.dtype} differs from frame 0's {first.shape} {first.dtype}"
                )
            f.write(img.tobytes())
            count += 1
        if first is None:
            raise ValueError("frame_format='npy' needs at least one frame (its shape and dtype)")
        f.seek(0)
        f.write(_npy_header(first, count))
    return count


def _npy_header(frame: np.ndarray, count: int) -> bytes:
    """An .npy version 1.0 header for ``count`` frames like ``frame``, always 128 bytes long."""
    d = {"descr": np.lib.format.dtype_to_descr(frame.dtype), "fortran_order": False, "shape": (count, *frame.shape)}
    text = repr(d).encode("latin1")
    size = 128
    return np.lib.format.MAGIC_PREFIX + b"\x01\x00" + (size - 10).to_bytes(2, "little") + text.ljust(size - 11) + b"\n"


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")

"""Phone sensor logs -> one :class:`SensorLog` (device frame, seconds, "up" convention).

Formats read (column names as their apps document them; see docs/import.md):

``sensorlogger``  Sensor Logger (tszheichoi), the zip export or its unzipped folder: ``Gravity.csv``
    (``time`` ns since the Unix epoch, ``seconds_elapsed``, ``x``, ``y``, ``z`` m/s^2),
    ``Orientation.csv`` (``qx``, ``qy``, ``qz``, ``qw``, ``roll``, ``pitch``, ``yaw``),
    ``Gyroscope.csv`` (``x``, ``y``, ``z`` rad/s), ``TotalAcceleration.csv`` (Android), and
    ``Metadata.csv`` (``platform``). Gravity points up on Android and down on iOS unless the app's
    "Standardise Units & Frames" was on (``standardised=True``).
``phyphox``       phyphox CSV export (one file, or the export folder/zip): ``Time (s)`` (since the
    experiment started), ``Acceleration x (m/s^2)`` ... (the "Acceleration with g" experiment),
    ``Gyroscope x (rad/s)`` ...; comma, tab or semicolon separated (decimal comma accepted).
``gnsslogger``    Android's GnssLogger text log: rows ``Accel,utcTimeMillis,elapsedRealtimeNanos,
    AccelXMps2,AccelYMps2,AccelZMps2``, ``UncalAccel`` (+ bias columns, subtracted), ``Gyro`` /
    ``UncalGyro`` (rad/s, drift subtracted).
``sensorlog``     SensorLog (iOS) CSV: ``loggingTime(txt)``, ``motionTimestamp_sinceReboot(s)``,
    ``motionGravityX(G)`` ... (g, pointing down), ``motionQuaternionW(R)`` ... , ``motionRotationRateX(rad/s)`` ...
``generic``       occjax's own: ``t_s`` and any of ``up_x, up_y, up_z`` (opposite to gravity, any
    scale), ``acc_x, acc_y, acc_z`` (accelerometer including gravity, at rest pointing up),
    ``qw, qx, qy, qz`` (device to world, world z up), ``gyro_x, gyro_y, gyro_z`` (rad/s).

Everything is converted to the device frame of Android (x right, y up the screen, z out of it),
"up" = opposite to gravity, times in seconds (``absolute``: Unix UTC seconds, else the log's own
zero). Quaternions are device-to-world unless the log's gravity says otherwise (checked in
:mod:`occjax.importer.capture`).
"""

from __future__ import annotations

import csv
import dataclasses
import datetime as _dt
import io
import os
import zipfile
from pathlib import Path

import numpy as np

FORMATS = ("sensorlogger", "phyphox", "gnsslogger", "sensorlog", "generic")
G = 9.80665


class SensorLogError(ValueError):
    """A sensor log that cannot be read; the message names the file and the column or line."""


@dataclasses.dataclass
class Series:
    t: np.ndarray  # (N,) s, increasing
    v: np.ndarray  # (N, k)
    kind: str  # "gravity" | "accelerometer" | "quaternion" | "gyro"
    source: str  # file (and format) it came from


@dataclasses.dataclass
class SensorLog:
    format: str
    absolute: bool  # times are Unix UTC seconds
    up: Series | None = None  # gravity-like, device frame, pointing up (kind gravity or accelerometer)
    quat: Series | None = None  # (w, x, y, z), device to world
    gyro: Series | None = None  # rad/s, device frame
    platform: str | None = None
    notes: list = dataclasses.field(default_factory=list)

    def span(self) -> tuple[float, float]:
        ts = [s.t for s in (self.up, self.quat, self.gyro) if s is not None]
        return min(float(t[0]) for t in ts), max(float(t[-1]) for t in ts)


# -- small CSV helpers ---------------------------------------------------------------------------
class _Files:
    """A folder, a zip or one file, read by (case-insensitive) base name."""

    def __init__(self, path: Path):
        self.path = path
        self._zip = zipfile.ZipFile(path) if path.is_file() and zipfile.is_zipfile(path) else None
        if self._zip is not None:
            self._names = {Path(n).name.lower(): n for n in self._zip.namelist() if not n.endswith("/")}
        elif path.is_dir():
            self._names = {p.name.lower(): p for p in path.rglob("*") if p.is_file()}
        else:
            self._names = {path.name.lower(): path}

    def names(self) -> list[str]:
        return sorted(self._names)

    def has(self, name: str) -> bool:
        return name.lower() in self._names

    def text(self, name: str) -> tuple[str, str]:
        key = self._names[name.lower()]
        if self._zip is not None:
            return self._zip.read(key).decode("utf-8-sig", errors="replace"), f"{self.path}:{key}"
        return Path(key).read_text(encoding="utf-8-sig", errors="replace"), str(key)


def _table(text: str, where: str) -> tuple[list[str], list[list[str]]]:
    """Header and rows; the delimiter is the most frequent of , tab ; in the header (phyphox
    writes all three; with ';' it writes decimal commas, turned into points here)."""
    lines = [ln for ln in text.splitlines() if ln.strip()]
    if not lines:
        raise SensorLogError(f"{where}: empty file")
    delim = max(",\t;", key=lines[0].count)
    rows = list(csv.reader(io.StringIO("\n".join(lines)), delimiter=delim))
    if delim == ";":
        rows = [[c.replace(",", ".") for c in r] for r in rows]
    return [h.strip().strip('"') for h in rows[0]], rows[1:]


def _columns(header, rows, names, where) -> np.ndarray:
    idx = []
    for n in names:
        if n not in header:
            raise SensorLogError(f"{where}: missing column {n!r} (header is {header})")
        idx.append(header.index(n))
    out = np.empty((len(rows), len(names)))
    for r, row in enumerate(rows, start=2):
        if len(row) < len(header):
            raise SensorLogError(f"{where}: line {r}: {len(row)} values for {len(header)} columns")
        for j, k in enumerate(idx):
            raw = row[k].strip()
            try:
                out[r - 2, j] = float(raw)
            except ValueError:
                raise SensorLogError(f"{where}: line {r}, column {names[j]!r}: not a number: {raw!r}") from None
            if not np.isfinite(out[r - 2, j]):
                raise SensorLogError(f"{where}: line {r}, column {names[j]!r}: {raw!r} is not finite")
    return out


def _series(t, v, kind, where) -> Series:
    t = np.asarray(t, float)
    if t.size < 2:
        raise SensorLogError(f"{where}: {kind}: fewer than 2 samples")
    order = np.argsort(t, kind="stable")
    t, v = t[order], np.asarray(v, float)[order]
    keep = np.concatenate([[True], np.diff(t) > 0])  # repeated timestamps: keep the first
    return Series(t[keep], v[keep], kind, where)


# -- formats -------------------------------------------------------------------------------------
def _sensorlogger(files: _Files, standardised: bool) -> SensorLog:
    platform = None
    if files.has("Metadata.csv"):
        text, where = files.text("Metadata.csv")
        h, rows = _table(text, where)
        if "platform" in h and rows:
            platform = rows[0][h.index("platform")].strip().lower()
    flip = -1.0 if (platform == "ios" and not standardised) else 1.0  # iOS gravity points down
    log = SensorLog("sensorlogger", absolute=True, platform=platform)
    if platform == "ios" and not standardised:
        log.notes.append("Sensor Logger on iOS: gravity and acceleration sign-flipped to the Android convention")
    if files.has("Gravity.csv"):
        text, where = files.text("Gravity.csv")
        h, rows = _table(text, where)
        a = _columns(h, rows, ["time", "x", "y", "z"], where)
        log.up = _series(a[:, 0] * 1e-9, flip * a[:, 1:], "gravity", where)
    elif files.has("TotalAcceleration.csv"):
        text, where = files.text("TotalAcceleration.csv")
        h, rows = _table(text, where)
        a = _columns(h, rows, ["time", "x", "y", "z"], where)
        log.up = _series(a[:, 0] * 1e-9, flip * a[:, 1:], "accelerometer", where)
    if files.has("Orientation.csv"):
        text, where = files.text("Orientation.csv")
        h, rows = _table(text, where)
        a = _columns(h, rows, ["time", "qw", "qx", "qy", "qz"], where)
        log.quat = _series(a[:, 0] * 1e-9, a[:, 1:], "quaternion", where)
    if files.has("Gyroscope.csv"):
        text, where = files.text("Gyroscope.csv")
        h, rows = _table(text, where)
        a = _columns(h, rows, ["time", "x", "y", "z"], where)
        log.gyro = _series(a[:, 0] * 1e-9, a[:, 1:], "gyro", where)
    return log


def _phyphox(files: _Files) -> SensorLog:
    log = SensorLog("phyphox", absolute=False)
    for name in files.names():
        if not name.endswith((".csv", ".txt")):
            continue
        text, where = files.text(name)
        h, rows = _table(text, where)
        if "Time (s)" not in h:
            continue
        if "Acceleration x (m/s^2)" in h:
            a = _columns(
                h,
                rows,
                ["Time (s)", "Acceleration x (m/s^2)", "Acceleration y (m/s^2)", "Acceleration z (m/s^2)"],
                where,
            )
            log.up = _series(a[:, 0], a[:, 1:], "accelerometer", where)
        if "Gyroscope x (rad/s)" in h:
            a = _columns(
                h, rows, ["Time (s)", "Gyroscope x (rad/s)", "Gyroscope y (rad/s)", "Gyroscope z (rad/s)"], where
            )
            log.gyro = _series(a[:, 0], a[:, 1:], "gyro", where)
        if "Linear Acceleration x (m/s^2)" in h and log.up is None:
            log.notes.append(f"{where}: linear acceleration has no gravity: use the 'Acceleration with g' experiment")
    if log.up is None and log.gyro is None:
        raise SensorLogError(f"{files.path}: no phyphox 'Acceleration x (m/s^2)' or 'Gyroscope x (rad/s)' columns")
    return log


def _gnsslogger(files: _Files) -> SensorLog:
    (name,) = files.names()[:1] or [None]
    text, where = files.text(name)
    acc, gyr = [], []
    for n, line in enumerate(text.splitlines(), start=1):
        if not line or line.startswith("#"):
            continue
        f = line.split(",")
        kind = f[0].strip()
        if kind not in ("Accel", "UncalAccel", "Gyro", "UncalGyro"):
            continue
        try:
            vals = [float(x) for x in f[1:]]
        except ValueError:
            raise SensorLogError(f"{where}: line {n}: {kind} row with a non-number: {line[:80]!r}") from None
        need = 8 if kind.startswith("Uncal") else 5
        if len(vals) < need:
            raise SensorLogError(f"{where}: line {n}: {kind} row has {len(vals)} values, expected {need}")
        xyz = np.array(vals[2:5])
        if kind.startswith("Uncal"):
            xyz = xyz - np.array(vals[5:8])  # bias / drift estimates
        (acc if "Accel" in kind else gyr).append([vals[0] * 1e-3, *xyz])
    log = SensorLog("gnsslogger", absolute=True, platform="android")
    if acc:
        a = np.array(acc)
        log.up = _series(a[:, 0], a[:, 1:], "accelerometer", where)
    if gyr:
        a = np.array(gyr)
        log.gyro = _series(a[:, 0], a[:, 1:], "gyro", where)
    if log.up is None:
        raise SensorLogError(f"{where}: no Accel or UncalAccel rows (enable the sensors in GnssLogger)")
    return log


def _logging_time(s: str) -> float | None:
    for fmt in ("%Y-%m-%d %H:%M:%S.%f %z", "%Y-%m-%dT%H:%M:%S.%f%z", "%Y-%m-%d %H:%M:%S %z"):
        try:
            return _dt.datetime.strptime(s.strip(), fmt).timestamp()
        except ValueError:
            continue
    return None


def _sensorlog(files: _Files) -> SensorLog:
    (name,) = files.names()[:1] or [None]
    text, where = files.text(name)
    h, rows = _table(text, where)
    t = None
    absolute = False
    if "loggingTime(txt)" in h and rows:
        k = h.index("loggingTime(txt)")
        parsed = [_logging_time(r[k]) if len(r) > k else None for r in rows]
        if all(p is not None for p in parsed):
            t, absolute = np.array(parsed), True
    if t is None:
        key = "motionTimestamp_sinceReboot(s)"
        if key not in h:
            raise SensorLogError(f"{where}: neither a parseable 'loggingTime(txt)' nor {key!r}")
        t = _columns(h, rows, [key], where)[:, 0]
    log = SensorLog("sensorlog", absolute=absolute, platform="ios")
    if "motionGravityX(G)" in h:
        g = _columns(h, rows, ["motionGravityX(G)", "motionGravityY(G)", "motionGravityZ(G)"], where)
        log.up = _series(t, -G * g, "gravity", where)  # CoreMotion's gravity points down
    q = ["motionQuaternionW(R)", "motionQuaternionX(R)", "motionQuaternionY(R)", "motionQuaternionZ(R)"]
    if all(c in h for c in q):
        log.quat = _series(t, _columns(h, rows, q, where), "quaternion", where)
    w = ["motionRotationRateX(rad/s)", "motionRotationRateY(rad/s)", "motionRotationRateZ(rad/s)"]
    if all(c in h for c in w):
        log.gyro = _series(t, _columns(h, rows, w, where), "gyro", where)
    if log.up is None and log.quat is None:
        raise SensorLogError(f"{where}: no motionGravity or motionQuaternion columns (enable CoreMotion in SensorLog)")
    return log


def _generic(files: _Files) -> SensorLog:
    (name,) = files.names()[:1] or [None]
    text, where = files.text(name)
    h, rows = _table(text, where)
    if "t_s" not in h:
        raise SensorLogError(f"{where}: missing column 't_s' (header is {h})")
    t = _columns(h, rows, ["t_s"], where)[:, 0]
    log = SensorLog("generic", absolute=False)
    for cols, kind, attr in (
        (["up_x", "up_y", "up_z"], "gravity", "up"),
        (["acc_x", "acc_y", "acc_z"], "accelerometer", "up"),
        (["qw", "qx", "qy", "qz"], "quaternion", "quat"),
        (["gyro_x", "gyro_y", "gyro_z"], "gyro", "gyro"),
    ):
        if all(c in h for c in cols) and getattr(log, attr) is None:
            setattr(log, attr, _series(t, _columns(h, rows, cols, where), kind, where))
    if log.up is None and log.quat is None:
        raise SensorLogError(f"{where}: needs up_x,up_y,up_z or acc_x,acc_y,acc_z or qw,qx,qy,qz (header is {h})")
    return log


def detect_format(path: str | os.PathLike) -> str:
    """The format of a sensor log (see the module docstring)."""
    files = _Files(Path(path))
    if files.has("Gravity.csv") or files.has("Orientation.csv") or files.has("TotalAcceleration.csv"):
        return "sensorlogger"
    for name in files.names():
        text, _ = files.text(name)
        head = text[:4000]
        if any(ln.startswith(("Accel,", "UncalAccel,", "# Accel,", "# UncalAccel,")) for ln in head.splitlines()):
            return "gnsslogger"
        if "loggingTime(txt)" in head or "motionGravityX(G)" in head:
            return "sensorlog"
        if "Time (s)" in head:
            return "phyphox"
        if "t_s" in head.splitlines()[0] if head else False:
            return "generic"
    raise SensorLogError(f"{path}: not a sensor log this importer knows (formats: {', '.join(FORMATS)})")


def read_sensor_log(path: str | os.PathLike, fmt: str = "auto", *, standardised: bool = False) -> SensorLog:
    """Read a phone sensor log (folder, zip or file) into a :class:`SensorLog`."""
    p = Path(path)
    if not p.exists():
        raise SensorLogError(f"{p}: sensor log not found")
    if fmt == "auto":
        fmt = detect_format(p)
    if fmt not in FORMATS:
        raise SensorLogError(f"unknown sensor log format {fmt!r} (known: {', '.join(FORMATS)})")
    if fmt in ("gnsslogger", "sensorlog", "generic") and not p.is_file():
        raise SensorLogError(f"{p}: a {fmt} log is one file")
    files = _Files(p)
    if fmt == "sensorlogger":
        return _sensorlogger(files, standardised)
    return {"phyphox": _phyphox, "gnsslogger": _gnsslogger, "sensorlog": _sensorlog, "generic": _generic}[fmt](files)

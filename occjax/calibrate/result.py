"""Calibration result files, format ``occjax-calibration/1`` (documented in docs/calibration.md).

A JSON object::

    {"format": "occjax-calibration/1", "resolution": [w, h],
     "focal_px": 652.1, "sigma_focal_px": 1.9, "cx": 399.5, "cy": 299.5,
     "sigma_cx": 0.0, "sigma_cy": 0.0, "k1": -0.1, "sigma_k1": 0.002, "k2": 0.0, "p1": 0.0, "p2": 0.0,
     "k3": 0.0, "row_time_s": 2.1e-05, "sigma_row_time_s": 4e-08,
     "frames_used": 37, "source": "...", "created_utc": "...", "details": {...}}

``resolution`` and ``format`` are required and at least one of ``focal_px`` / ``row_time_s``;
every other number may be null (unknown). ``sigma_*`` are 1-sigma. ``k1, k2, p1, p2, k3`` are
OpenCV's radial-tangential distortion coefficients (null or absent: no distortion known; they do
not change with the resolution). ``locate`` and ``fit`` read it
with :func:`load_calibration` (``--calibration FILE``); :func:`scale_calibration` converts it to
another resolution of the same sensor mode.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from datetime import UTC, datetime
from pathlib import Path

from occjax.geometry.camera import DISTORTION_TERMS

FORMAT = "occjax-calibration/1"
NUMBERS = (
    ("focal_px", "sigma_focal_px", "cx", "cy", "sigma_cx", "sigma_cy")
    + DISTORTION_TERMS
    + tuple(f"sigma_{k}" for k in DISTORTION_TERMS)
    + ("row_time_s", "sigma_row_time_s")
)
POSITIVE = ("focal_px", "row_time_s")


def _bad(path, field, msg):
    raise ValueError(f"{path}: field '{field}': {msg}")


def validate_calibration(cal: dict, path="<calibration>") -> dict:
    """Check a calibration dict; returns a copy with every known key present (None if absent)."""
    if not isinstance(cal, dict):
        _bad(path, "<root>", "must be a JSON object")
    if cal.get("format") != FORMAT:
        _bad(path, "format", f"expected {FORMAT!r}, got {cal.get('format')!r}")
    res = cal.get("resolution")
    if (
        not isinstance(res, list | tuple)
        or len(res) != 2
        or not all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in res)
    ):
        _bad(path, "resolution", f"expected [width, height] positive integers, got {res!r}")
    out = dict(cal)
    out["resolution"] = [int(res[0]), int(res[1])]
    for k in NUMBERS:
        v = cal.get(k)
        if v is None:
            out[k] = None
            continue
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            _bad(path, k, f"expected a finite number or null, got {v!r}")
        if (k in POSITIVE and v <= 0) or (k.startswith("sigma") and v < 0):
            _bad(path, k, f"must be {'positive' if k in POSITIVE else 'non-negative'}, got {v!r}")
        out[k] = float(v)
    if out["focal_px"] is None and out["row_time_s"] is None:
        _bad(path, "focal_px", "a calibration needs focal_px or row_time_s (both are null/absent)")
    fu = cal.get("frames_used")
    if fu is not None and (isinstance(fu, bool) or not isinstance(fu, int) or fu < 0):
        _bad(path, "frames_used", f"expected a non-negative integer, got {fu!r}")
    out.setdefault("frames_used", None)
    out.setdefault("source", None)
    return out


def load_calibration(path, width=None, height=None) -> dict:
    """Read and validate a calibration file; raises ValueError naming the file and field.

    With ``width, height`` (the recording's frame size) the calibration is returned at that
    resolution: unchanged if equal, scaled (:func:`scale_calibration`) if the aspect ratio is the
    same, transposed if the frame is the calibration rotated by 90 degrees (portrait vs landscape:
    f kept, cx and cy swapped, ``rotated`` noted), otherwise refused.
    """
    p = Path(path)
    try:
        cal = json.loads(p.read_text())
    except FileNotFoundError:
        raise
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{p}: not a readable JSON calibration file: {exc}") from exc
    cal = validate_calibration(cal, p)
    if width is None and height is None:
        return cal
    w0, h0 = cal["resolution"]
    w, h = int(width if width is not None else w0), int(height if height is not None else h0)
    if [w, h] == [w0, h0]:
        return cal
    if abs(w / h - w0 / h0) < 1e-3:
        return scale_calibration(cal, (w, h))
    if abs(w / h - h0 / w0) < 1e-3:
        rot = dict(
            cal,
            resolution=[h0, w0],
            cx=cal["cy"],
            cy=cal["cx"],
            sigma_cx=cal["sigma_cy"],
            sigma_cy=cal["sigma_cx"],
            p1=cal["p2"],  # the tangential terms swap with the axes (radial ones are symmetric)
            p2=cal["p1"],
            sigma_p1=cal["sigma_p2"],
            sigma_p2=cal["sigma_p1"],
            rotated=True,
        )
        if cal["row_time_s"] is not None:
            rot["row_time_note"] = "calibration frames were rotated by 90 deg: check readout_axis"
        rot = validate_calibration(rot, p)
        return rot if [h0, w0] == [w, h] else scale_calibration(rot, (w, h))
    raise ValueError(
        f"{p}: field 'resolution': calibration is for {w0}x{h0}, the recording is {w}x{h} "
        "(different aspect ratio: a crop, not a scaling; calibrate at this resolution)"
    )


def make_calibration(resolution, **fields) -> dict:
    """A validated calibration dict with ``format`` and ``created_utc`` filled in."""
    cal = {"format": FORMAT, "resolution": [int(resolution[0]), int(resolution[1])]}
    cal.update({k: v for k, v in fields.items()})
    cal.setdefault("created_utc", datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"))
    return validate_calibration(cal)


def write_calibration(path, cal: dict) -> Path:
    """Validate and write atomically (temporary file + rename)."""
    cal = validate_calibration(cal, path)
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", dir=p.parent)
    with os.fdopen(fd, "w") as fh:
        json.dump(cal, fh, indent=1, default=_default)
        fh.write("\n")
    os.replace(tmp, p)
    return p


def merge_calibrations(old: dict, new: dict) -> dict:
    """``new`` overrides ``old`` where it has a value (e.g. add a row time to a focal calibration);
    the resolutions must agree."""
    old, new = validate_calibration(old), validate_calibration(new)
    if old["resolution"] != new["resolution"]:
        raise ValueError(
            f"cannot merge calibrations of different resolutions {old['resolution']} and {new['resolution']}"
        )
    out = dict(old)
    for k, v in new.items():
        if v is not None:
            out[k] = v
    srcs = [s for s in (old.get("source"), new.get("source")) if s]
    out["source"] = "; ".join(dict.fromkeys(srcs)) or None
    return validate_calibration(out)


def scale_calibration(cal: dict, resolution) -> dict:
    """The calibration at another resolution of the same field of view (binning/scaling, no crop):
    f, cx, cy and their sigmas scale with the width ratio (pixel centres: (c + 0.5) s - 0.5); the
    aspect ratio must match. Row time scales with the inverse height ratio (same read-out)."""
    cal = validate_calibration(cal)
    w0, h0 = cal["resolution"]
    w, h = int(resolution[0]), int(resolution[1])
    if abs(w / h - w0 / h0) > 1e-3:
        raise ValueError(f"cannot scale {w0}x{h0} to {w}x{h}: aspect ratios differ (a crop, not a scale)")
    s = w / w0
    out = dict(cal, resolution=[w, h])
    for k in ("focal_px", "sigma_focal_px", "sigma_cx", "sigma_cy"):
        if cal[k] is not None:
            out[k] = cal[k] * s
    for k in ("cx", "cy"):
        if cal[k] is not None:
            out[k] = (cal[k] + 0.5) * s - 0.5
    for k in ("row_time_s", "sigma_row_time_s"):
        if cal[k] is not None:
            out[k] = cal[k] * h0 / h
    out["source"] = f"{cal.get('source') or ''} (scaled from {w0}x{h0})".strip()
    return validate_calibration(out)


def _default(o):
    try:
        import numpy as np

        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, np.ndarray):
            return o.tolist()
    except ImportError:  # pragma: no cover
        pass
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")

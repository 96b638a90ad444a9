"""LED map CSV -> the recording's ``leds`` list.

Header line, then one row per LED: ``id,x,y,z`` plus optional ``diameter`` and ``tone_hz``
(column names may carry a unit suffix, ``x_m``/``x_in``...; lengths in ``units``, default metres).
World frame: z up (docs/recording-format.md).
"""

from __future__ import annotations

import csv
import math
import os
from pathlib import Path

UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254, "ft": 0.3048}


class LedMapError(ValueError):
    """The LED map is malformed; the message names the file, the line and the column."""


def _find(header, name):
    for h in header:
        base = h.strip().lower()
        if base == name or base.split("_")[0] == name and base.split("_")[-1] in UNITS:
            return header.index(h)
    return None


def read_led_map(path: str | os.PathLike, *, units: str = "m", scheme: str = "2fsook") -> list[dict]:
    """[{"id", "position_m", "diameter_m"?, "tone_hz"?}] from a CSV (see the module docstring)."""
    p = Path(path)
    if units not in UNITS:
        raise LedMapError(f"units must be one of {sorted(UNITS)}, got {units!r}")
    scale = UNITS[units]
    try:
        rows = list(csv.reader(p.read_text(encoding="utf-8-sig").splitlines()))
    except OSError as exc:
        raise LedMapError(f"{p}: cannot read the LED map: {exc}") from exc
    rows = [r for r in rows if r and any(c.strip() for c in r) and not r[0].lstrip().startswith("#")]
    if len(rows) < 2:
        raise LedMapError(f"{p}: needs a header (id,x,y,z[,diameter][,tone_hz]) and at least one LED")
    header = [h.strip() for h in rows[0]]
    cols = {k: _find(header, k) for k in ("id", "x", "y", "z", "diameter")}
    cols["tone_hz"] = next((i for i, h in enumerate(header) if h.lower() in ("tone_hz", "tone", "freq_hz")), None)
    missing = [k for k in ("id", "x", "y", "z") if cols[k] is None]
    if missing:
        raise LedMapError(f"{p}: missing column(s) {missing} (header is {header})")
    if scheme == "tone" and cols["tone_hz"] is None:
        raise LedMapError(f"{p}: scheme 'tone' needs a tone_hz column (header is {header})")
    leds, seen = [], {}
    for n, row in enumerate(rows[1:], start=2):

        def num(key, row=row, n=n):
            i = cols[key]
            if i is None or i >= len(row) or not row[i].strip():
                return None
            try:
                v = float(row[i])
            except ValueError:
                raise LedMapError(f"{p}: line {n}, column {header[i]!r}: not a number: {row[i]!r}") from None
            if not math.isfinite(v):
                raise LedMapError(f"{p}: line {n}, column {header[i]!r}: {row[i]!r} is not finite")
            return v

        led_id = num("id")
        if led_id is None or led_id != int(led_id) or led_id < 0:
            raise LedMapError(f"{p}: line {n}, column 'id': a non-negative integer is required")
        led_id = int(led_id)
        if led_id in seen:
            raise LedMapError(f"{p}: line {n}: duplicate id {led_id} (first on line {seen[led_id]})")
        seen[led_id] = n
        xyz = [num(k) for k in ("x", "y", "z")]
        if any(v is None for v in xyz):
            raise LedMapError(f"{p}: line {n}: x, y and z are required")
        led = {"id": led_id, "position_m": [v * scale for v in xyz]}
        d = num("diameter")
        if d is not None:
            if d <= 0:
                raise LedMapError(f"{p}: line {n}, column 'diameter': must be positive")
            led["diameter_m"] = d * scale
        tone = num("tone_hz")
        if tone is not None:
            led["tone_hz"] = tone
        elif scheme == "tone":
            raise LedMapError(f"{p}: line {n}, column 'tone_hz': required for scheme 'tone'")
        leds.append(led)
    return leds

"""Device database lookup: model string -> intrinsics (and row time) at a resolution.

The database is ``occjax/calibrate/data/devices.json`` (format ``occjax-devices/1``, package data),
derived by :func:`build_database` from the source of truth ``calibration/devices.json`` (the
published base figures with their sources; ``python scripts/calibration_devices_build.py``
rebuilds it); every number carries its source and derivation.
Model strings match case-, spacing- and punctuation-insensitively against the model name and its
aliases (``"nexus5"``, ``"LG-D821"``, ``"Google  PIXEL"``); vendor words and parenthesised
codenames are tried too (``"LGE Nexus 5 (hammerhead)"``), never substrings (``"Pixel 3a"`` is
not a ``"Pixel"``); otherwise a
:class:`DeviceNotFound` error lists the closest names ("did you mean ...").
"""

from __future__ import annotations

import difflib
import json
import re
from functools import lru_cache
from pathlib import Path

DB_FORMAT = "occjax-devices/1"
DEFAULT_DB = Path(__file__).resolve().parent / "data" / "devices.json"  # package data: wheels carry it


class DeviceNotFound(KeyError, ValueError):
    """The model string matches no device in the database; ``suggestions`` lists close names."""

    def __init__(self, query, suggestions):
        self.query, self.suggestions = query, suggestions
        hint = f"; did you mean {' or '.join(repr(s) for s in suggestions)}?" if suggestions else ""
        super().__init__(f"unknown device {query!r}{hint} (database: {DEFAULT_DB.name}; list with list_devices())")

    def __str__(self):
        return self.args[0]


_VENDORS = {"lg", "lge", "google", "samsung", "apple", "sony"}


def _norm(s: str) -> str:
    return re.sub(r"[^a-z0-9]", "", s.lower())


@lru_cache(maxsize=4)
def _load(path: str) -> dict:
    p = Path(path)
    try:
        db = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"{p}: cannot read device database: {exc}") from exc
    if db.get("format") != DB_FORMAT:
        raise ValueError(f"{p}: field 'format': expected {DB_FORMAT!r}, got {db.get('format')!r}")
    return db


def load_database(path=None) -> dict:
    return _load(str(path or DEFAULT_DB))


def list_devices(path=None) -> list[str]:
    return [d["model"] for d in load_database(path)["devices"]]


def find_device(model: str, path=None) -> dict:
    """The database entry for a model string (see the module docstring)."""
    devs = load_database(path)["devices"]
    names = {}
    for d in devs:
        for n in [d["model"], *d.get("aliases", [])]:
            names[_norm(n)] = d
    q = _norm(model)
    if not q:
        raise DeviceNotFound(model, [])
    if q in names:
        return names[q]
    # "LGE Nexus 5 (hammerhead)": try the string without vendor words / parentheses, and each
    # parenthesised part alone (a codename); never a substring ("Pixel 3a" is not a "Pixel")
    inner = re.findall(r"\(([^)]*)\)", model)
    outer = re.sub(r"\([^)]*\)", " ", model)
    words = [w for w in re.split(r"[^A-Za-z0-9]+", outer) if w and w.lower() not in _VENDORS]
    for cand in [_norm("".join(words)), *(_norm(x) for x in inner)]:
        if cand in names:
            return names[cand]
    close = difflib.get_close_matches(q, list(names), n=3, cutoff=0.6)
    sugg = []
    for n in close:
        m = names[n]["model"]
        if m not in sugg:
            sugg.append(m)
    raise DeviceNotFound(model, sugg)


def device_intrinsics(model: str, resolution=None, path=None) -> dict:
    """Intrinsics of ``model`` at ``resolution=(w, h)`` (default: native).

    Returns dict: model, resolution, focal_px, cx, cy, row_time_s (None if unknown),
    sigma_row_time_s, derived (True), source (one line per number). A resolution not listed is
    derived by scaling the native focal length by the ratio of the long sides (so a portrait
    600x800 frame of a 3264x2448 sensor scales by 800/3264), principal point at the centre.
    """
    d = find_device(model, path)
    W0, H0 = d["native_resolution"]
    w, h = (W0, H0) if resolution is None else (int(resolution[0]), int(resolution[1]))
    if w <= 0 or h <= 0:
        raise ValueError(f"resolution must be positive, got {resolution!r}")
    row = next((r for r in d["resolutions"] if r["resolution"] == [w, h]), None)
    if row is not None:
        rt = row["row_time_s"]
        return dict(
            model=d["model"],
            resolution=[w, h],
            focal_px=row["focal_px"]["value"],
            cx=row["cx"]["value"],
            cy=row["cy"]["value"],
            row_time_s=rt.get("value"),
            sigma_row_time_s=rt.get("sigma"),
            derived=True,
            verified_here=d.get("verified_here", False),
            source=dict(
                focal_px=row["focal_px"]["how"] + " (" + row["focal_px"]["source"] + ")",
                cx=row["cx"]["how"],
                cy=row["cy"]["how"],
                row_time_s=rt.get("how", "") + (f" ({rt['source']})" if "source" in rt else ""),
            ),
        )
    native = next(r for r in d["resolutions"] if r["resolution"] == [W0, H0])
    s = max(w, h) / max(W0, H0)
    f = native["focal_px"]["value"] * s
    return dict(
        model=d["model"],
        resolution=[w, h],
        focal_px=f,
        cx=(w - 1) / 2,
        cy=(h - 1) / 2,
        row_time_s=None,
        sigma_row_time_s=None,
        derived=True,
        verified_here=d.get("verified_here", False),
        source=dict(
            focal_px=f"{native['focal_px']['how']}, scaled by long side {max(w, h)}/{max(W0, H0)} "
            f"(assumes the full sensor is binned/scaled, not cropped)",
            cx="image centre (assumed)",
            cy="image centre (assumed)",
            row_time_s="unknown for this mode: measure it with occjax calibrate --row-time",
        ),
    )


def build_database(source: dict) -> dict:
    """The ``occjax-devices/1`` database from its source (``calibration/devices.json``, format
    ``occjax-device-sources/1``): per device and resolution, focal length in px derived from the
    published focal length (mm) and pixel pitch, principal point at the centre, row time from the
    third-party measurements (one line delay, or a frame read-out time / rows)."""
    if source.get("format") != "occjax-device-sources/1":
        raise ValueError(
            f"device sources: field 'format': expected 'occjax-device-sources/1', got {source.get('format')!r}"
        )
    sources = source["sources"]
    return dict(
        format=DB_FORMAT,
        note=source["database_note"],
        devices=[_entry(d, sources, source["resolutions"]) for d in source["devices"]],
    )


def _entry(d, sources, resolutions):
    W0, H0 = d["native"]
    f0 = d["focal_mm"] / (d["pitch_um"] * 1e-3)
    out = []
    for res in resolutions:
        w, h = (W0, H0) if res is None else res
        scale = w / W0
        crop = abs(w / h - W0 / H0) > 1e-3
        how = (
            f"{d['focal_mm']} mm / {d['pitch_um']} um = {f0:.1f} px at the native {W0}x{H0}"
            + ("" if res is None else f", scaled by {w}/{W0}")
            + (
                " assuming the mode keeps the full sensor width and crops rows (video modes with "
                "stabilisation crop more: then f is larger)"
                if crop
                else ""
            )
        )
        r = dict(
            resolution=[w, h],
            focal_px=dict(value=round(f0 * scale, 1), derived=True, how=how, source=sources["spec"]),
            cx=dict(value=(w - 1) / 2, derived=True, how="image centre (assumed, not measured)"),
            cy=dict(value=(h - 1) / 2, derived=True, how="image centre (assumed, not measured)"),
            row_time_s=dict(value=None, how="unknown for this mode: measure it with occjax calibrate --row-time"),
        )
        for m in d["row"]:
            if m["resolution"] == [w, h]:
                if "line_delay_us" in m:
                    v, s, how = m["line_delay_us"] * 1e-6, m["sigma_us"] * 1e-6, "published line delay"
                else:
                    v = m["frame_readout_ms"] * 1e-3 / h
                    s = m["sigma_ms"] * 1e-3 / h
                    how = f"published frame readout time {m['frame_readout_ms']} ms / {h} rows"
                r["row_time_s"] = dict(
                    value=v,
                    sigma=s,
                    derived=False,
                    measured_by="third party",
                    how=how,
                    source=sources[m["source"]],
                    **({"note": m["note"]} if "note" in m else {}),
                )
        out.append(r)
    dev = dict(
        model=d["model"],
        aliases=d["aliases"],
        camera=d["camera"],
        sensor=d["sensor"],
        native_resolution=d["native"],
        pixel_pitch_um=dict(value=d["pitch_um"], source=sources["spec"]),
        focal_length_mm=dict(value=d["focal_mm"], source=sources["spec"]),
        verified_here=False,
        resolutions=out,
    )
    if "paper" in d:
        dev["used_by"] = d["paper"]
    return dev

"""The decoder on the simulator's phone-photo scenarios (12 MP portrait JPEG, veiling glare, domed and
hot-spot discs, 4 % reflections, lit doorway and wall lights, lens distortion): IDs against truth,
and the band frequency error versus distance, core only against the whole extent.

* ``phone-photo-tone``: 6 photos 1.5-8 m from 6 tone beacons (2-5 kHz); per LED-photo the decoded
  region nearest the true centre (within 5 px), its ID (or ``reflection_of``) against the truth,
  and its frequency error against the LED's true tone (``truth_leds.csv`` ``freq_hz``), decoded
  with ``whole_extent`` on and off. "periods" = the disc's extent along the read-out (lines)
  x tone x t_r: the acceptance counts LEDs with >= 1 period across the core.
* ``phone-photo-2fsook``: a 24-frame burst of the paper's rig; track IDs against the truth.

Usage: python scripts/decode_phone_photos.py [--seeds 1,2,3]
Writes benchmarks/results/decode_phone_photos.json and docs/figures/decode_phone_freq_error.png.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from occjax.decode import decode_recording  # noqa: E402
from occjax.io import read_recording  # noqa: E402
from occjax.sim import Simulation  # noqa: E402


def _truth(rec):
    with open(rec.extra_path("truth_leds.csv")) as f:
        return [r for r in csv.DictReader(f) if r["visible"] == "1" and r["cut_by_border"] == "0"]


def _match(leds, r, tol=5.0):
    u, v = float(r["u_px"]), float(r["v_px"])
    d = [np.hypot(o["center_px"][0] - u, o["center_px"][1] - v) for o in leds]
    return (leds[int(np.argmin(d))], min(d)) if d and min(d) < tol else (None, min(d, default=np.inf))


def tone_study(seed, tmp):
    rec = read_recording(Simulation("phone-photo-tone", seed=seed).write(Path(tmp) / f"tone{seed}"))
    tr = rec.row_time_s
    truth = _truth(rec)
    rows = []
    res = {w: decode_recording(rec, whole_extent=w) for w in (True, False)}
    for r in truth:
        if r["kind"] not in ("tone", "reflection"):
            continue
        i = int(r["frame"])
        # lines across the disc: its extent along the read-out axis (u for "cols")
        ext = (
            float(r["bbox_u1"]) - float(r["bbox_u0"])
            if rec.readout_axis == "cols"
            else float(r["bbox_v1"]) - float(r["bbox_v0"])
        )
        row = {"seed": seed, "frame": i, "kind": r["kind"], "id": int(r["led_id"]), "distance_m": float(r["distance_m"]),
               "tone_hz": float(r["freq_hz"]), "lines": ext, "periods": ext * float(r["freq_hz"]) * tr}  # fmt: skip
        for w, dec in res.items():
            fr = next(f for f in dec.frames if f["index"] == i)
            o, dist = _match(fr["leds"], r)
            key = "whole" if w else "core"
            row[key] = None if o is None else {
                "id": o["id"], "reflection_of": o.get("reflection_of"), "freq_hz": o["freq_hz"],
                "rel_err": o["freq_hz"] / float(r["freq_hz"]) - 1, "band_lines": o["band_lines"][2],
                "core_lines": o["core_lines"][2], "centre_err_px": dist,
            }  # fmt: skip
        rows.append(row)
    false = []  # regions given an ID that are not that tone LED (within 5 px)
    for f in res[True].frames:
        here = [r for r in truth if int(r["frame"]) == f["index"]]
        for d in f["leds"]:
            if d["id"] is None:
                continue
            o = [
                r
                for r in here
                if np.hypot(float(r["u_px"]) - d["center_px"][0], float(r["v_px"]) - d["center_px"][1]) < 5
            ]
            if not any(r["kind"] == "tone" and int(r["led_id"]) == d["id"] for r in o):
                false.append({"frame": f["index"], "center_px": d["center_px"], "id": d["id"]})
    return rows, false


def fsook_study(seed, tmp):
    s = Simulation("phone-photo-2fsook", seed=seed)
    rec = read_recording(s.write(Path(tmp) / f"fsook{seed}"))
    truth = _truth(rec)
    out = {}
    for w in (True, False):
        dec = decode_recording(rec, whole_extent=w)
        right = wrong = unassigned = 0
        for r in truth:
            if r["kind"] != "occ":
                continue
            fr = next(f for f in dec.frames if f["index"] == int(r["frame"]))
            o, _ = _match(fr["leds"], r)
            if o is None or o["id"] is None:
                unassigned += 1
            elif o["id"] == int(r["led_id"]):
                right += 1
            else:
                wrong += 1
        claimed_twice = sum(
            len(ids) - len(set(ids))
            for f in dec.frames
            for ids in [[d["id"] for d in f["leds"] if d["id"] is not None]]
        )
        out["whole" if w else "core"] = {
            "led_frames_right": right, "wrong": wrong, "unassigned": unassigned, "claimed_twice": claimed_twice,
            "tracks": [(t["id"], t["status"], t.get("reflection_of")) for t in dec.tracks],
        }  # fmt: skip
    return out


def figure(rows, seeds, path):
    """|relative frequency error| vs distance, core only and whole extent."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.6, 4.2))
    direct = [r for r in rows if r["kind"] == "tone"]
    for key, mk, lab in (("core", "x", "core only (disc)"), ("whole", "o", "whole extent (core + halo)")):
        pts = [(r["distance_m"], abs(r[key]["rel_err"])) for r in direct if r[key]]
        ax.semilogy(*zip(*pts, strict=True), mk, ms=5, alpha=0.7, label=lab, mfc="none" if mk == "o" else None)
        d = sorted({round(r["distance_m"]) for r in direct})
        med = [np.median([abs(r[key]["rel_err"]) for r in direct if r[key] and round(r["distance_m"]) == x]) for x in d]
        ax.semilogy(d, med, "-", lw=1.5, color="C0" if key == "core" else "C1")
    ax.axhline(0.5 * 0.125, color="gray", ls=":", lw=1)
    ax.text(1.5, 0.5 * 0.125 * 1.15, "half the 3.5/4 kHz spacing", fontsize=8, color="gray")
    ax.set_xlabel("distance camera-LED (m)")
    ax.set_ylabel("|relative frequency error|")
    ax.set_title(f"phone-photo-tone, seeds {seeds}: LED-photos, medians per metre", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/decode_phone_photos.json"))
    ap.add_argument("--fig", default=str(ROOT / "docs/figures/decode_phone_freq_error.png"))
    ap.add_argument("--no-fsook", action="store_true")
    ap.add_argument("--figure-only", action="store_true", help="redraw the figure from --out")
    args = ap.parse_args()
    if args.figure_only:
        d = json.loads(Path(args.out).read_text())
        figure(d["rows"], d["seeds"], args.fig)
        return
    seeds = [int(s) for s in args.seeds.split(",")]
    rows, false, fsook = [], [], {}
    with tempfile.TemporaryDirectory() as tmp:
        for seed in seeds:
            r, f = tone_study(seed, tmp)
            rows += r
            false += f
            print(f"tone seed {seed}: {len(r)} LED-photos", flush=True)
            if not args.no_fsook:
                fsook[seed] = fsook_study(seed, tmp)
                print(f"2fsook seed {seed}: {fsook[seed]['whole']}", flush=True)
    summary = {}
    for key in ("whole", "core"):
        direct = [r for r in rows if r["kind"] == "tone" and r["periods"] >= 1.0]
        refl = [r for r in rows if r["kind"] == "reflection"]
        summary[key] = {
            "leds_ge_1_period": len(direct),
            "ids_right": sum(1 for r in direct if r[key] and r[key]["id"] == r["id"]),
            "ids_wrong": sum(1 for r in direct if r[key] and r[key]["id"] not in (None, r["id"])),
            "unassigned_or_missed": sum(1 for r in direct if not r[key] or r[key]["id"] is None),
            "below_1_period": {
                "n": sum(1 for r in rows if r["kind"] == "tone" and r["periods"] < 1.0),
                "wrong": sum(
                    1
                    for r in rows
                    if r["kind"] == "tone" and r["periods"] < 1.0 and r[key] and r[key]["id"] not in (None, r["id"])
                ),  # fmt: skip
            },
            "reflections": len(refl),
            "reflections_claiming_an_id": sum(1 for r in refl if r[key] and r[key]["id"] is not None),
            "reflections_reported": sum(1 for r in refl if r[key] and r[key]["reflection_of"] == r["id"]),
        }
        print(key, summary[key])
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps({"seeds": seeds, "summary": summary, "fsook": fsook, "rows": rows,
                                          "false_ids": false}, indent=1, default=str))  # fmt: skip
    figure(rows, seeds, args.fig)
    print("wrote", args.out, args.fig)


if __name__ == "__main__":
    main()

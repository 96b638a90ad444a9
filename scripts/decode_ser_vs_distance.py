"""Symbol error rate and centre error of ``occjax.decode`` versus distance, on simulator renders.

Renders the paper camera (600x800, 20 fps, 1/8000 s, t_r = 41.7 us, 17 cm LEDs, fx = 650 px)
looking straight up at 3 OCC LEDs + 1 illumination LED from distances 1..D m (the simulator's
``distance-sweep`` scenario, with the ceiling raised so distances beyond 8 m fit), decodes the
recording with ``occjax.decode.decode_recording`` (which reads pixels + meta only), and compares
with the simulator's ``truth_leds.csv`` here, outside the decoder:

* symbol error rate: a decided symbol (0/1) that differs from the truth symbol, over LED-frames
  whose LED is fully visible and holds no symbol boundary; erasure rate: such LED-frames the
  decoder left unknown (missed region, low confidence);
* LED IDs per distance (tracks); centre error (decoded centre vs projected LED centre) and, for
  comparison, the paper's contour centre (centre of the thresholded bright pixels' bounding box);
* stripe periods per LED image: 2 r f t_r for f0 and f1.

Usage: python scripts/decode_ser_vs_distance.py [--frames-per-distance 48] [--max-distance 12]
Writes benchmarks/results/decode_ser_vs_distance.json and docs/figures/decode_ser_vs_distance.png.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import sys
import tempfile
import time
import warnings
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from occjax.decode import decode_recording  # noqa: E402
from occjax.io import read_recording  # noqa: E402
from occjax.sim import Simulation, get_scenario  # noqa: E402
from occjax.sim import trajectory as T  # noqa: E402


def sweep_scenario(distances, ceiling_z):
    base = get_scenario("distance-sweep")
    leds = tuple(dataclasses.replace(s, position_m=(s.position_m[0], s.position_m[1], ceiling_z)) for s in base.leds)

    def traj(n, fps, rng):
        pos = [(0.0, 0.0, ceiling_z - d) for d in distances]
        return T.grid(n, pos, hold=max(1, n // len(pos)), tremor_rad=0.2 * np.pi / 180, rng=rng)

    return dataclasses.replace(base, leds=leds, trajectory=traj, default_frames=len(distances) * 48)


class Segment:
    """A recording restricted to frames [start, stop) (same attributes as occjax.io.Recording)."""

    def __init__(self, rec, start, stop):
        self._rec, self._start, self._stop = rec, start, stop

    def __getattr__(self, name):
        return getattr(self._rec, name)

    def iter_frames(self):
        for i in range(self._start, self._stop):
            try:
                yield i, self._rec.read_frame(i)
            except Exception as exc:  # reported like the reader does
                yield i, exc


def read_truth(path):
    with open(path) as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        for k, v in r.items():
            if k not in ("kind",):
                try:
                    r[k] = float(v)
                except ValueError:
                    pass
    return rows


def paper_contour_centre(img, box):
    """The paper's centre: middle of the bounding box of the thresholded (Otsu) bright pixels."""
    x0, y0, x1, y1 = box
    crop = img[y0:y1, x0:x1]
    _, m = cv2.threshold(crop, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    ys, xs = np.nonzero(m)
    if xs.size == 0:
        return None
    return x0 + 0.5 * (xs.min() + xs.max()), y0 + 0.5 * (ys.min() + ys.max())


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames-per-distance", type=int, default=48)
    ap.add_argument("--max-distance", type=int, default=12)
    ap.add_argument("--distances", type=str, default=None, help="comma-separated distances (m) instead of 1..max")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jpeg", type=int, default=None)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "decode_ser_vs_distance.json"))
    ap.add_argument("--fig", default=str(ROOT / "docs" / "figures" / "decode_ser_vs_distance.png"))
    args = ap.parse_args(argv)
    if args.distances:
        distances = [float(d) for d in args.distances.split(",")]
    else:
        distances = [float(d) for d in range(1, args.max_distance + 1)]
    scen = sweep_scenario(distances, max(distances) + 0.5)
    n = len(distances) * args.frames_per_distance
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        sim = Simulation(scen, n_frames=n, seed=args.seed, jpeg_quality=args.jpeg)
        path = sim.write(Path(tmp) / "rec")
        t_render = time.perf_counter() - t0
        rec = read_recording(path)
        t0 = time.perf_counter()
        # each distance is decoded on its own (tracks would otherwise carry an ID decoded at a
        # shorter distance into the next segment)
        frames, tracks, all_warnings = {}, {}, []
        fpd = args.frames_per_distance
        for j in range(len(distances)):
            seg = Segment(rec, j * fpd, min((j + 1) * fpd, n))
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                res = decode_recording(seg)
            all_warnings += res.warnings
            for fr in res.frames:
                for o in fr["leds"]:
                    o["track"] = (j, o["track"])
                frames[fr["index"]] = fr["leds"]
            tracks.update({(j, t["track"]): t for t in res.tracks})
        t_dec = time.perf_counter() - t0
        truth = read_truth(rec.extra_path("truth_leds.csv"))
        imgs = {}
        per = {d: dict(n=0, err=0, erased=0, boundary=0, cen=[], cen_paper=[], diam=[], ids=set()) for d in distances}
        code = rec.line_code
        tr = rec.row_time_s
        for r in truth:
            if r["kind"] != "occ" or not r["visible"] or r["cut_by_border"] or r["visible_fraction"] < 0.999:
                continue
            i = int(r["frame"])
            d = distances[min(i // args.frames_per_distance, len(distances) - 1)]
            s = per[d]
            leds = frames.get(i, [])
            u, v = r["u_px"], r["v_px"]
            dist = [np.hypot(o["center_px"][0] - u, o["center_px"][1] - v) for o in leds]
            o = leds[int(np.argmin(dist))] if dist and min(dist) < max(3.0, 0.5 * r["semi_minor_px"]) else None
            s["diam"].append(2 * r["semi_major_px"])
            if o is not None:
                s["cen"].append(float(np.hypot(o["center_px"][0] - u, o["center_px"][1] - v)))
                s["ids"].add((int(r["led_id"]), tracks[o["track"]]["id"], tracks[o["track"]]["status"]))
                if i not in imgs:
                    imgs = {
                        i: cv2.cvtColor(rec.read_frame(i), cv2.COLOR_BGR2GRAY)
                        if rec.read_frame(i).ndim == 3
                        else rec.read_frame(i)
                    }
                box = (int(r["bbox_u0"]) - 3, int(r["bbox_v0"]) - 3, int(r["bbox_u1"]) + 4, int(r["bbox_v1"]) + 4)
                pc = paper_contour_centre(imgs[i], box)
                if pc is not None:
                    s["cen_paper"].append(float(np.hypot(pc[0] - u, pc[1] - v)))
            if r["boundary_in_image"]:
                s["boundary"] += 1
                continue
            s["n"] += 1
            if o is None or o["symbol"] is None:
                s["erased"] += 1
            elif o["symbol"] != int(r["symbol"]):
                s["err"] += 1
    rows = []
    for d in distances:
        s = per[d]
        diam = float(np.median(s["diam"])) if s["diam"] else float("nan")
        ids_ok = all(st == "ok" and got == want for want, got, st in s["ids"]) and bool(s["ids"])
        rows.append(
            {
                "distance_m": d,
                "led_diameter_px": diam,
                "periods_f0": diam * code.f0_hz * tr,
                "periods_f1": diam * code.f1_hz * tr,
                "led_frames": s["n"],
                "boundary_frames": s["boundary"],
                "symbol_errors": s["err"],
                "erasures": s["erased"],
                "ser": s["err"] / max(s["n"], 1),
                "erasure_rate": s["erased"] / max(s["n"], 1),
                "ser_upper95": (3.0 if s["err"] == 0 else s["err"] + 2 * np.sqrt(s["err"])) / max(s["n"], 1),
                "ids": sorted([list(x) for x in s["ids"]], key=str),
                "ids_all_correct": ids_ok,
                "centre_err_median_px": float(np.median(s["cen"])) if s["cen"] else None,
                "centre_err_p95_px": float(np.percentile(s["cen"], 95)) if s["cen"] else None,
                "paper_centre_err_median_px": float(np.median(s["cen_paper"])) if s["cen_paper"] else None,
                "paper_centre_err_p95_px": float(np.percentile(s["cen_paper"], 95)) if s["cen_paper"] else None,
            }
        )
    allc = [c for d in distances for c in per[d]["cen"]]
    allp = [c for d in distances for c in per[d]["cen_paper"]]
    summary = {
        "frames": n,
        "jpeg": args.jpeg,
        "render_s": t_render,
        "decode_s": t_dec,
        "centre_err_median_px": float(np.median(allc)),
        "centre_err_p95_px": float(np.percentile(allc, 95)),
        "paper_centre_err_median_px": float(np.median(allp)),
        "paper_centre_err_p95_px": float(np.percentile(allp, 95)),
        "max_distance_ser_below_1e-3": max(
            [r["distance_m"] for r in rows if r["ser"] < 1e-3 and r["erasure_rate"] < 0.05 and r["ids_all_correct"]]
            or [0]
        ),
    }
    out = {"per_distance": rows, "summary": summary, "warnings": all_warnings}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1, default=str) + "\n")
    nan = float("nan")
    print(
        f"{'d_m':>4} {'diam':>6} {'per_f0':>6} {'n':>5} {'err':>4} {'eras':>5} {'SER':>8} {'eras%':>6} {'IDs':>4} "
        f"{'cen_med':>7} {'cen95':>6} {'paper_med':>9} {'paper95':>7}"
    )
    for r in rows:
        print(
            f"{r['distance_m']:4.0f} {r['led_diameter_px']:6.1f} {r['periods_f0']:6.2f} {r['led_frames']:5d} "
            f"{r['symbol_errors']:4d} {r['erasures']:5d} {r['ser']:8.1e} {100 * r['erasure_rate']:6.1f} "
            f"{'ok' if r['ids_all_correct'] else 'BAD':>4} "
            f"{r['centre_err_median_px'] or nan:7.3f} {r['centre_err_p95_px'] or nan:6.3f} "
            f"{r['paper_centre_err_median_px'] or nan:9.2f} {r['paper_centre_err_p95_px'] or nan:7.2f}"
        )
    print(json.dumps(summary, indent=1))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    d = [r["distance_m"] for r in rows]
    ax[0].semilogy(d, [max(r["ser"], 1e-5) for r in rows], "o-", label="symbol error rate (decided)")
    ax[0].semilogy(d, [max(r["erasure_rate"], 1e-5) for r in rows], "s--", label="erasure rate (unknown)")
    ax[0].semilogy(d, [r["ser_upper95"] for r in rows], ":", color="gray", label="SER 95% upper bound")
    ax[0].axhline(1e-3, color="r", lw=0.8, label="target 1e-3")
    ax[0].axvline(2, color="k", lw=0.8, ls="--", label="paper: reliable to 2 m")
    ax[0].set_xlabel("distance (m)")
    ax[0].set_ylabel("rate (1e-5 = none seen)")
    ax[0].legend(fontsize=7)
    ax[0].set_title("600x800, t_r 41.7 us, 17 cm LED")
    ax2 = ax[1]
    ax2.plot(d, [r["periods_f0"] for r in rows], "o-", label="f0 periods across LED")
    ax2.plot(d, [r["periods_f1"] for r in rows], "s-", label="f1 periods across LED")
    ax2.set_xlabel("distance (m)")
    ax2.set_ylabel("stripe periods in LED image")
    ax2.legend(fontsize=7)
    fig.tight_layout()
    Path(args.fig).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.fig, dpi=110)
    print("wrote", args.out, args.fig)


if __name__ == "__main__":
    main()

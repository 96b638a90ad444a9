"""Tone IDs on short records: right / wrong / unassigned against the record length, over renders
the decoder was not designed on, and the simulator's tone scenarios.

Renders: the independent ``occjax/testing/stripes.py`` renderer, 5 (or 4) tone beacons, each off its
nominal tone by N(0, 0.4 %), one frame per recording (``decode_recording``, so the IDs are the
decoder's own: the frame assignment at confidence >= 0.99). The LED radius is set by the periods
of the lowest tone across the disc (``2 r f_min t_r``). Cases vary the line time (10-40 us), the
exposure, clipping (brightness 0.8-3x full scale), the tone curve, JPEG quality, blur, the
read-out axis, veiling glare (the whole-extent measurement) and the tone set; the first two are
the ones the tone likelihood was developed on (``lumia``, ``lumia-glare``).
Simulator: ``tone``, ``tone-calibration`` and ``phone-photo-tone`` (multi-frame recordings; IDs
per LED-frame against ``truth_leds.csv``).

Renders are cached (``--cache``), so the same frames can be decoded by another checkout in the
same run: ``--code /path/to/checkout`` imports that checkout's ``occjax`` (before/after).

Usage: OMP_NUM_THREADS=1 python scripts/decode_tone_short_study.py [--renders 6] [--only lumia,tr10]
       [--code /tmp/base] [--out benchmarks/results/decode_tone_short_study.json]
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if "--code" in sys.argv:  # decode with another checkout (same renders): import its occjax first
    sys.path.insert(0, str(Path(sys.argv[sys.argv.index("--code") + 1]).resolve()))
else:
    sys.path.insert(0, str(ROOT))

import argparse  # noqa: E402
import csv  # noqa: E402
import importlib.util  # noqa: E402
import json  # noqa: E402
import tempfile  # noqa: E402
import warnings  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402


# the renderer and the rig builder of this tree, by file (with --code, ``occjax`` is the other
# checkout's package)
def _load(name, rel):
    spec = importlib.util.spec_from_file_location(name, ROOT / rel)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod  # (dataclasses look their module up while it executes)
    spec.loader.exec_module(mod)
    return mod


_load("_stripes", "occjax/testing/stripes.py")
rig = _load("_tone_rig", "occjax/testing/tone_rig.py")

import occjax  # noqa: E402
from occjax.decode import decode_recording  # noqa: E402
from occjax.io import read_recording  # noqa: E402

PERIODS = (0.7, 0.85, 1.0, 1.2, 1.45, 1.7, 2.1)  # of the lowest tone across the disc
GLARE = (0.3, 6.0, 150.0)
CASES = {
    "lumia": {},
    "lumia-glare": dict(glare=GLARE),
    "tr10": dict(row_time_s=10e-6),
    "tr15-cols-glare": dict(row_time_s=15e-6, readout="cols", glare=GLARE, exposure_s=6e-5),
    "tr30": dict(row_time_s=30e-6),
    "tr40": dict(row_time_s=40e-6, exposure_s=5e-5),
    "exp50us": dict(exposure_s=5e-5),
    "exp300us": dict(exposure_s=3e-4),
    "linear-unclipped": dict(brightness=0.8, gamma=None, jpeg_quality=None),
    "clip3x": dict(brightness=3.0),
    "jpeg60-blur2": dict(jpeg_quality=60, blur_sigma=2.0),
    "cols": dict(readout="cols"),
    "tones-2345k": dict(tones=(2000.0, 3000.0, 4000.0, 5000.0)),
    "tones-1.5-3.5k-paper": dict(
        tones=(1500.0, 2000.0, 2500.0, 3000.0, 3500.0), row_time_s=1 / 24000, exposure_s=1 / 8000
    ),  # fmt: skip
}
# held out (--heldout): factors and seeds neither tone-likelihood session looked at before the
# likelihood was fixed (git 095360a); the calibration claim is measured on these
HELDOUT = {
    "h-tr12-exp500us": dict(row_time_s=12e-6, exposure_s=5e-4),
    "h-tr25-colour-jpeg75": dict(row_time_s=25e-6, colour=True, jpeg_quality=75),
    "h-blur3": dict(blur_sigma=3.0),
    "h-motion4": dict(motion_px=4.0),
    "h-dim-noisy": dict(brightness=0.5, full_well=500.0, read_noise=0.01),
    "h-bright-bg": dict(background=0.12, jpeg_quality=80),
    "h-gamma1.8-clip2x-weakglare": dict(gamma=1.8, brightness=2.0, glare=(0.1, 4.0, 100.0)),
    "h-tones-3-5.4k": dict(tones=(3000.0, 3600.0, 4200.0, 4800.0, 5400.0)),
    "h-tones-10pct": dict(tones=(2000.0, 2200.0, 2420.0, 2662.0, 2928.2)),
    "h-cols-tr18-jpeg50": dict(readout="cols", row_time_s=18e-6, jpeg_quality=50),
}
CONF_EDGES = (0.9, 0.99, 0.999, 0.9999, 1.0 + 1e-12)  # calibration bins of the reported confidence
SIM = ("tone", "tone-calibration", "phone-photo-tone")


def _render(case, periods, seed, cache: Path):
    kw = {**rig.DEFAULTS, **CASES.get(case, HELDOUT.get(case, {}))}
    tones = kw.get("tones", rig.TONES5)
    r = rig.radius_for_periods(periods, tones, kw["row_time_s"])
    leds = rig.rig_leds(r, seed, tones, brightness=kw["brightness"], readout=kw.get("readout", "rows"))
    path = cache / f"{case}-{periods:.2f}-{seed}.png"
    if not path.exists():
        cv2.imwrite(str(path), rig.render_rig(leds, seed, **kw))
    return path, leds, tones, kw, r


def _decode_one(path, leds, tones, kw, tmp: Path):
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    meta = rig.rig_meta(img, tones, row_time_s=kw["row_time_s"], exposure_s=kw["exposure_s"],
                        readout=kw.get("readout", "rows"))  # fmt: skip
    out = []
    for x, led in zip(rig.decode_rig(img, leds, meta, tmp, path.stem, min_led_px=10), leds, strict=True):
        o = x.pop("region")
        x.update(found=o is not None, freq_hz=None if o is None else o["freq_hz"], true_hz=led.freq_hz,
                 lines=None if o is None else o["band_lines"][2])  # fmt: skip
        out.append(x)
    return out


def _sim_case(name, seed, cache: Path, tmp: Path):
    from occjax.sim import Simulation

    path = cache / f"sim-{name}-{seed}"
    if not path.exists():
        kw = {"n_frames": 30} if name == "tone" else {}
        Simulation(name, seed=seed, **kw).write(path)
    rec = read_recording(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = decode_recording(rec)
    with open(rec.extra_path("truth_leds.csv")) as f:
        truth = [r for r in csv.DictReader(f) if r["visible"] == "1" and r["cut_by_border"] == "0"]
    frames = {fr["index"]: fr["leds"] for fr in res.frames}
    out = []
    for r in truth:
        if r["kind"] != "tone":
            continue
        leds = frames.get(int(r["frame"]), [])
        u, v = float(r["u_px"]), float(r["v_px"])
        d = [np.hypot(o["center_px"][0] - u, o["center_px"][1] - v) for o in leds]
        o = leds[int(np.argmin(d))] if d and min(d) < 5.0 else None
        out.append({"true": int(r["led_id"]), "id": None if o is None else o["id"], "found": o is not None,
                    "confidence": None if o is None else o.get("confidence"), "label": rig.label(o),
                    "lines": None if o is None else o["band_lines"][2]})  # fmt: skip
    # every other region that claims an ID is wrong (a reflection, a wall light)
    claimed = sum(1 for fr in res.frames for o in fr["leds"] if o["id"] is not None)
    return out, claimed


def _counts(rows):
    right = sum(1 for x in rows if x["id"] is not None and x["id"] == x["true"])
    wrong = sum(1 for x in rows if x["id"] is not None and x["id"] != x["true"])
    return {"right": right, "wrong": wrong, "unassigned": len(rows) - right - wrong, "n": len(rows)}


def _calibration(rows):
    """Labels (the frame assignment's best option where it is an ID, reported or not) by
    confidence bin: n, wrong, expected wrong (sum of 1 - confidence), and for each threshold c the
    error rate among labels at confidence >= c against its bound 1 - c (c >= 0.99: the reported IDs)."""
    given = [x for x in rows if x.get("label", x["id"]) is not None and x["confidence"] is not None]
    for x in given:
        x.setdefault("label", x["id"])
    conf = np.array([x["confidence"] for x in given], np.float64)
    bad = np.array([x["label"] != x["true"] for x in given], bool)
    bins = []
    for lo, hi in zip(CONF_EDGES[:-1], CONF_EDGES[1:], strict=True):
        m = (conf >= lo) & (conf < hi)
        bins.append({"from": lo, "to": min(hi, 1.0), "n": int(m.sum()), "wrong": int(bad[m].sum()),
                     "expected_wrong": float((1 - conf[m]).sum())})  # fmt: skip
    below = int((conf < CONF_EDGES[0]).sum())
    at = [{"c": c, "n": int((conf >= c).sum()), "wrong": int(bad[conf >= c].sum()),
           "rate": float(bad[conf >= c].mean()) if (conf >= c).any() else None, "bound": 1 - c}
          for c in CONF_EDGES[:-1]]  # fmt: skip
    return {"bins": bins, "reported_below_first_bin": below, "at_least": at}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--renders", type=int, default=6)
    ap.add_argument("--only", default=None, help="comma-separated cases (render cases and sim:NAME)")
    ap.add_argument("--sim-seeds", default="1,2")
    ap.add_argument("--heldout", action="store_true", help="the held-out cases (HELDOUT) at other seeds, no sim")
    ap.add_argument("--seed", type=int, default=None, help="render seeds 100 s + SEED (default 7; --heldout: 53)")
    ap.add_argument("--cache", default=str(Path(tempfile.gettempdir()) / "occjax_tone_short_cache"))
    ap.add_argument("--code", default=None, help="decode with the occjax of this checkout (same renders)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/decode_tone_short_study.json"))
    args = ap.parse_args()
    cache = Path(args.cache)
    cache.mkdir(parents=True, exist_ok=True)
    only = None if args.only is None else set(args.only.split(","))
    seed = args.seed if args.seed is not None else (53 if args.heldout else 7)
    result = {"code": str(Path(occjax.__file__).parent.parent), "seed": seed, "cases": {}, "sim": {}}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for case in HELDOUT if args.heldout else CASES:
            if only is not None and case not in only:
                continue
            per = {}
            for periods in PERIODS:
                rows = []
                for s in range(args.renders):
                    path, leds, tones, kw, r = _render(case, periods, 100 * s + seed, cache)
                    rows += _decode_one(path, leds, tones, kw, tmp)
                per[f"{periods:.2f}"] = {"radius_px": r, **_counts(rows), "leds": rows}
            result["cases"][case] = per
            print(f"{case:22s} " + " ".join(f"{p}:{v['right']}/{v['wrong']}/{v['unassigned']}" for p, v in per.items()),
                  flush=True)  # fmt: skip
        for name in () if args.heldout else SIM:
            if only is not None and f"sim:{name}" not in only:
                continue
            rows, claimed = [], 0
            for seed in [int(x) for x in args.sim_seeds.split(",")]:
                r_, c_ = _sim_case(name, seed, cache, tmp)
                rows += r_
                claimed += c_
            c = _counts(rows)
            c["other_regions_with_id"] = claimed - c["right"] - c["wrong"]
            result["sim"][name] = {**c, "leds": rows}
            print(f"sim {name:18s} {c['right']}/{c['wrong']}/{c['unassigned']} (other regions with an ID: "
                  f"{c['other_regions_with_id']})", flush=True)  # fmt: skip
    allrows = [x for per in result["cases"].values() for v in per.values() for x in v["leds"]]
    allrows += [x for v in result["sim"].values() for x in v["leds"]]
    tot = _counts(allrows)
    result["total"] = tot
    result["calibration"] = cal = _calibration(allrows)
    for a in cal["at_least"]:
        print(f"confidence >= {a['c']}: {a['wrong']} wrong of {a['n']} (bound {a['bound']:.4f})")
    print(f"total right/wrong/unassigned {tot['right']}/{tot['wrong']}/{tot['unassigned']} of {tot['n']}; "
          f"wrong share of IDs given {tot['wrong'] / max(tot['right'] + tot['wrong'], 1):.4f}")  # fmt: skip
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=0))
    print("wrote", args.out)


if __name__ == "__main__":
    main()

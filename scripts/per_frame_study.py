"""The per-frame path (`occjax locate --per-frame`) on the fault study's clean scenarios: frames
`ok` beyond max(5 sigma, 2 cm) ("bad ok"), the median error, and the coverage of the per-axis 95 %
intervals, for the per-frame settings given (motion static / auto, pixel sigma fixed / the
decoder's covariances). Same run, same decoded frames for every setting.

    python scripts/per_frame_study.py [--scenarios paper-table3,paper-walk] [--out FILE]

Writes docs/results/per_frame_study.json (or --out)."""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
_spec = importlib.util.spec_from_file_location("model_check_faults", ROOT / "scripts" / "model_check_faults.py")
mcf = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(mcf)

OUT = ROOT / "docs" / "results" / "per_frame_study.json"
SETTINGS = {
    "instants-0.3px": {"motion": "static", "pixel_sigma": 0.3},
    "auto-0.3px": {"motion": "auto", "pixel_sigma": 0.3},
    "auto-decoder-cov": {"motion": "auto", "pixel_sigma": None},
}
Z95 = 1.959963984540054


def stats(res, rec):
    t = rec.truth
    truth = {int(f): np.array([x, y, z]) for f, x, y, z in zip(t["frame"], t["x_m"], t["y_m"], t["z_m"], strict=True)}
    ok = [f for f in res.frames if f["status"] == "ok" and f["sigma_m"] is not None and f["index"] in truth]
    err = np.array([np.asarray(f["position_m"]) - truth[f["index"]] for f in ok]).reshape(-1, 3)
    sig = np.array([f["sigma_m"] for f in ok]).reshape(-1, 3)
    e = np.linalg.norm(err, axis=1)
    bad = e > np.maximum(5 * np.linalg.norm(sig, axis=1), 0.02)
    counts: dict[str, int] = {}
    for f in res.frames:
        counts[f["status"]] = counts.get(f["status"], 0) + 1
    notes = [w for w in res.warnings if w.startswith("per frame:")]
    return {
        "n_frames": len(res.frames),
        "status_counts": counts,
        "n_ok": len(ok),
        "bad_ok": int(bad.sum()),
        "bad_ok_frames": [int(f["index"]) for f, b in zip(ok, bad, strict=True) if b],
        "ok_error_median_m": float(np.median(e)) if e.size else None,
        "ok_error_max_m": float(np.max(e)) if e.size else None,
        "coverage_95_per_axis": float(np.mean(np.abs(err) <= Z95 * sig)) if e.size else None,
        "median_abs_z": float(np.median(np.abs(err) / sig)) if e.size else None,
        "note": notes[0] if notes else None,
    }


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenarios", default="paper-table3,paper-walk,paper-walk-1mps,calibration")
    ap.add_argument("--settings", default=",".join(SETTINGS))
    ap.add_argument("--out", default=str(OUT))
    a = ap.parse_args()
    from occjax.locate import locate_recording

    by_name = {s[0]: s for s in mcf.SCENARIOS}
    out = {"revision": mcf._decoder_hash(), "settings": {}, "scenarios": {}}
    for name in a.scenarios.split(","):
        sc = by_name[name]
        rec = mcf.recording(*sc)
        dec = mcf.decoded(rec, *sc)
        out["scenarios"][name] = {"frames": sc[1], "seed": sc[2]}
        for label in a.settings.split(","):
            kw = SETTINGS[label]
            out["settings"][label] = kw
            t0 = time.perf_counter()
            res = locate_recording(rec, decoded=dec, per_frame=True, **kw)
            s = stats(res, rec)
            s["solve_s"] = time.perf_counter() - t0
            out["scenarios"][name][label] = s
            print(
                f"{name:16s} {label:18s} ok {s['n_ok']:4d}/{s['n_frames']} bad_ok {s['bad_ok']:3d} "
                f"med {1e3 * (s['ok_error_median_m'] or np.nan):7.2f} mm cov95 {s['coverage_95_per_axis'] or np.nan:.3f} "
                f"|z| {s['median_abs_z'] or np.nan:.2f}  {s['status_counts']}  ({s['solve_s']:.0f} s)",
                flush=True,
            )
            if s["note"]:
                print("    " + s["note"], flush=True)
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(out, indent=1))
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()

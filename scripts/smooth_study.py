"""The smoothed recording model (``occjax locate --smooth``) against the unsmoothed one, same decodes.

    python scripts/recording_model_data.py --out DATA                  # renders + decodes (once)
    python scripts/smooth_study.py --data DATA [--only paper-walk-1mps] [--cases none b1_n1] [--max-frames 60]

Per recording and imu.csv case (scripts/recording_model_study.py's IMU_CASES): ``locate`` with the
default recording model and with ``smooth=True``; over the `ok` frames the median error, per-axis
coverage of the 95 % intervals, frames ok / flagged; over every frame with a fix the error against
the Cramer-Rao bound of each fit's own model at the simulator's truth (``crlb_at``: poses, IMU
offsets and, for the smoothed state, the truth's velocities between frames). Each ``locate`` runs
twice: ``first_call_s`` includes compiling the solver's programs for this shape (once per machine
and occjax source), ``solve_s`` is the second (warm) call; ``lm_rounds`` / ``lm_iterations`` the
variance-component rounds (LM solves) and LM iterations of each ``solve_recording`` call;
``by_class`` the z statistics of every frame with a fix by its LEDs (:func:`by_class`). Writes
docs/results/smooth_study.json.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from recording_model_data import load_decoded  # noqa: E402
from recording_model_study import IMU_CASES, evaluate, imu_variant, truth_bias  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def truth_states(rec, idx):
    """(R world->camera (F, 3, 3), C (F, 3), (w (F, 3) camera axes rad/s, v (F, 3) m/s)) of the
    simulator's truth at the frames idx: the velocities of each frame's interval to the next frame
    (the simulator's piecewise-geodesic motion), the last interval's for the last frame."""
    from occjax.geometry.rotation import attitude_to_R_wc, so3_log_np

    tr = rec.truth
    row = {int(f): k for k, f in enumerate(tr["frame"])}
    k = np.array([row[int(i)] for i in idx])
    R = np.stack([np.asarray(attitude_to_R_wc(tr["roll_rad"][j], tr["pitch_rad"][j], tr["yaw_rad"][j])).T for j in k])
    C = np.stack([tr["x_m"][k], tr["y_m"][k], tr["z_m"][k]], 1)
    t = np.asarray(tr["t_s"], float)[k] if "t_s" in tr.dtype.names else np.arange(len(k)) / 30.0
    dt = np.diff(t)[:, None]
    v = np.diff(C, axis=0) / dt
    w = -so3_log_np(R[1:] @ np.swapaxes(R[:-1], 1, 2)) / dt
    return R, C, (np.vstack([w, w[-1:]]), np.vstack([v, v[-1:]]))


def by_class(res, rec):
    """RMS z per axis, max |z| and median error over every frame with a fix (any status), per kind of
    frame: 4+ LEDs, 3 LEDs in a triangle, 3 LEDs on a line, 2 LEDs (the last two are determined
    through the neighbours in the smoothed model, and are untestable)."""
    led = rec.led_positions()
    tr = rec.truth
    truth = {
        int(f): np.array([x, y, z]) for f, x, y, z in zip(tr["frame"], tr["x_m"], tr["y_m"], tr["z_m"], strict=True)
    }
    rows = {}
    for f in res.frames:
        if f["position_m"] is None or f["sigma_m"] is None or not np.all(np.isfinite(f["sigma_m"])):
            continue
        w = np.array([led[i] for i in f["leds"] if i in led])
        if len(w) >= 4:
            kind = "4+"
        elif len(w) == 3:
            sv = np.linalg.svd(w - w.mean(0), compute_uv=False)
            kind = "3 on a line" if sv[1] < 1e-3 * sv[0] else "3"
        elif len(w) == 2:
            kind = "2"
        else:
            continue
        d = np.array(f["position_m"]) - truth[f["index"]]
        rows.setdefault(kind, []).append((d, d / np.array(f["sigma_m"]), f["status"]))
    out = {}
    for kind, r in rows.items():
        d, z = np.array([x[0] for x in r]), np.array([x[1] for x in r])
        st = [x[2] for x in r]
        out[kind] = {
            "n": len(r), "status": {k: st.count(k) for k in sorted(set(st))},
            "median_error_mm": round(float(np.median(np.linalg.norm(d, axis=1)) * 1e3), 2),
            "rms_z": np.sqrt(np.mean(z**2, 0)).round(2).tolist(), "max_abs_z": round(float(np.abs(z).max()), 1),
            "coverage95": np.mean(np.abs(z) < 1.96, 0).round(3).tolist(),
        }  # fmt: skip
    return out


def run(rec, dec, case, smooth, calls=2):
    import occjax.geometry.recording as recording_model
    from occjax.geometry.recording import crlb_at
    from occjax.locate import frames_to_arrays, locate_recording

    saved, rec.imu = rec.imu, imu_variant(rec, case)
    got, solve = [], recording_model.solve_recording
    recording_model.solve_recording = lambda *a, **k: got.append(solve(*a, **k)) or got[-1]
    try:
        walls = []
        for _ in range(calls):  # the first call compiles (once per machine and source), the second is a user's
            got.clear()
            t0 = time.perf_counter()
            res = locate_recording(rec, decoded=dec, smooth=smooth)
            walls.append(time.perf_counter() - t0)
    finally:
        recording_model.solve_recording = solve
        rec.imu = saved
    out = evaluate(res, rec)
    out["by_class"] = by_class(res, rec)
    out["first_call_s"] = round(walls[0], 1)
    out["solve_s"] = round(walls[-1], 2)
    if got:
        out["lm_rounds"] = [int(g.n_rounds) for g in got]
        out["lm_iterations"] = [int(g.n_iter) for g in got]
    st = [f["status"] for f in res.frames]
    out["status"] = {s: st.count(s) for s in sorted(set(st))}
    r = res.recording or {}
    out["set_aside"] = r.get("set_aside")
    out["pixel_factor"] = r.get("pixel_factor")
    out["process_noise"] = r.get("process_noise")
    out["motion"] = r.get("motion")
    if got and not r.get("set_aside"):
        idx = frames_to_arrays(dec.frames, rec.led_positions())[0]
        R, C, wv = truth_states(rec, idx)
        b = crlb_at(got[-1], R, C, truth_bias(rec, case) if case is not None else None, velocities=wv)
        bound = {int(i): b[k] for k, i in enumerate(idx)}
        tr = rec.truth
        truth = {
            int(f): np.array([x, y, z]) for f, x, y, z in zip(tr["frame"], tr["x_m"], tr["y_m"], tr["z_m"], strict=True)
        }
        e, c = [], []
        for f in res.frames:
            if f["status"] == "ok" and f["position_m"] is not None and np.all(np.isfinite(bound[f["index"]])):
                e.append(np.array(f["position_m"]) - truth[f["index"]])
                c.append(bound[f["index"]])
        if e:
            e, c = np.array(e) * 1e3, np.array(c) * 1e3
            out["crlb_truth_median_mm"] = np.median(c, 0).round(3).tolist()
            out["rms_error_mm"] = np.sqrt(np.mean(e**2, 0)).round(3).tolist()
            out["rms_error_over_crlb"] = (np.sqrt(np.mean(e**2, 0)) / np.sqrt(np.mean(c**2, 0))).round(3).tolist()
            out["coverage95_crlb"] = np.mean(np.abs(e / c) < 1.96, 0).round(3).tolist()
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--only", nargs="*", default=["paper-walk-1mps", "paper-walk"])
    ap.add_argument("--cases", nargs="*", default=["none", "b1_n1"])
    ap.add_argument("--max-frames", type=int, default=None)
    ap.add_argument("--models", nargs="*", default=["recording", "smooth"])
    ap.add_argument("--calls", type=int, default=2, help="locate calls per row (the last one timed; 1: no warm call)")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "results" / "smooth_study.json")
    a = ap.parse_args(argv)
    from occjax.io import read_recording

    results = json.loads(a.out.read_text()) if a.out.is_file() else {}
    for name in a.only:
        rec, dec = read_recording(a.data / name), load_decoded(a.data / name)
        if a.max_frames:
            dec.frames = dec.frames[: a.max_frames]
        key = f"{name}[:{a.max_frames}]" if a.max_frames else name
        for cname in a.cases:
            for model in a.models:
                row = run(rec, dec, IMU_CASES[cname], model == "smooth", a.calls)
                results.setdefault(key, {}).setdefault(cname, {})[model] = row
                print(f"{key} {cname} {model}: {json.dumps(row)}", file=sys.stderr, flush=True)
                a.out.parent.mkdir(parents=True, exist_ok=True)
                a.out.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()

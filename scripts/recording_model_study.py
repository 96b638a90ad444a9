"""The recording-level model against the per-frame solve, on every scenario (docs/recording-model.md).

    python scripts/recording_model_data.py --out DATA        # renders + decodes (once)
    python scripts/recording_model_study.py --data DATA [--only NAME ...] [--quick]

For each recording: the IMU as simulated, no IMU, and imu.csv rewritten from the truth with a
constant bias (0.5, 1 deg roll/pitch; 5 deg yaw) and white noise (0.2, 0.5, 1 deg); per case the
per-frame solve (``per_frame=True``) and the recording model (the default), median position error,
per-axis coverage of the 95 % intervals, the estimated offsets against the simulator's. Subsets:
frames with 2-3 LEDs; a near-level focal-free case (paper-table3 without camera.fx); the moving
camera's error against the Cramer-Rao bound of the model that knows the motion. Writes
docs/results/recording_model.json and docs/figures/recording_model_coverage.png.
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

DEG = np.pi / 180
ROOT = Path(__file__).resolve().parent.parent
IMU_CASES = {  # name -> (bias roll, pitch, yaw deg, noise roll/pitch deg, yaw deg) or None
    "simulated": "simulated",
    "none": None,
    "b0.5_n0.2": (0.5, -0.5, 5.0, 0.2, 1.0),
    "b1_n0.2": (1.0, -1.0, 5.0, 0.2, 1.0),
    "b1_n0.5": (1.0, -1.0, 5.0, 0.5, 1.0),
    "b1_n1": (-1.0, 1.0, -5.0, 1.0, 2.0),
}
SCENARIOS = (
    "paper-table3",
    "phone-1080p",
    "paper-walk",
    "paper-walk-1mps",
    "calibration",
    "independent-720p",
    "phone-photo-2fsook",
    "phone-photo-tone",
)


def imu_variant(rec, case, seed=0):
    """The recording's imu table for an IMU case (a new structured array), or None."""
    if case == "simulated":
        return rec.imu
    if case is None:
        return None
    br, bp, by, n, ny = case
    tr = rec.truth
    rng = np.random.default_rng(seed)
    F = len(tr["frame"])
    out = np.full(
        F,
        np.nan,
        dtype=rec.imu.dtype
        if rec.imu is not None
        else [(c, "f8") for c in ("frame", "t_s", "roll_rad", "pitch_rad", "yaw_rad")],
    )
    out["frame"] = tr["frame"]
    t = rec.imu["t_s"] if rec.imu is not None and len(rec.imu) == F else tr["frame"] / (rec.fps or 1.0)
    out["t_s"] = t
    out["roll_rad"] = tr["roll_rad"] + br * DEG + rng.normal(0, n * DEG, F)
    out["pitch_rad"] = tr["pitch_rad"] + bp * DEG + rng.normal(0, n * DEG, F)
    y = tr["yaw_rad"] + by * DEG + rng.normal(0, ny * DEG, F)
    out["yaw_rad"] = (y + np.pi) % (2 * np.pi) - np.pi
    return out


def truth_bias(rec, case):
    if case == "simulated":
        b = rec.meta["simulation"]["imu_bias_rad"]
        return np.array([b["roll"], b["pitch"], b["yaw"]])
    if case is None:
        return None
    return np.array(case[:3]) * DEG


def sample_bias(rec, imu, frames):
    """(3,) rad: the mean over ``frames`` of the IMU readings minus the true attitude (roll, pitch,
    yaw wrapped), i.e. the constant offset plus the mean of the noise over those frames; None
    without frames or IMU."""
    if imu is None or not len(frames):
        return None
    tr = rec.truth
    row = {int(f): k for k, f in enumerate(tr["frame"])}
    irow = {int(f): k for k, f in enumerate(imu["frame"])}
    ks = [(row[i], irow[i]) for i in frames if i in row and i in irow]
    if not ks:
        return None
    t, m = np.array([k for k, _ in ks]), np.array([k for _, k in ks])
    d = np.stack([imu[c][m] - tr[c][t] for c in ("roll_rad", "pitch_rad", "yaw_rad")], 1)
    return np.mean((d + np.pi) % (2 * np.pi) - np.pi, 0)


def evaluate(res, rec, mask_n=None):
    """Median error (m), per-axis coverage of the 95 % intervals and |z| medians over ok frames."""
    tr = rec.truth
    truth = {
        int(f): np.array([x, y, z]) for f, x, y, z in zip(tr["frame"], tr["x_m"], tr["y_m"], tr["z_m"], strict=True)
    }
    e, z, n = [], [], []
    for f in res.frames:
        if f["status"] != "ok" or f["position_m"] is None or f["sigma_m"] is None:
            continue
        d = np.array(f["position_m"]) - truth[f["index"]]
        e.append(d)
        z.append(d / np.array(f["sigma_m"]))
        n.append(len(f["leds"]))
    e, z, n = np.array(e).reshape(-1, 3), np.array(z).reshape(-1, 3), np.array(n)
    out = {"n_ok": int(len(e)), "n_frames": len(res.frames)}
    if len(e):
        err = np.linalg.norm(e, axis=1)
        out.update(
            median_error_mm=float(np.median(err) * 1e3),
            rms_error_mm=float(np.sqrt(np.mean(err**2)) * 1e3),
            coverage95=np.mean(np.abs(z) < 1.96, 0).round(4).tolist(),
            median_abs_z=np.median(np.abs(z), 0).round(3).tolist(),
        )
        few = n <= 3
        if few.any():
            out["few_leds"] = {"n": int(few.sum()), "median_error_mm": float(np.median(err[few]) * 1e3)}
    return out


def run_case(rec, dec, case, per_frame, **kw):
    from occjax.locate import locate_recording

    saved = rec.imu
    rec.imu = imu_variant(rec, case)
    try:
        t0 = time.perf_counter()
        res = locate_recording(rec, decoded=dec, per_frame=per_frame, **kw)
        wall = time.perf_counter() - t0
    finally:
        rec.imu = saved
    out = evaluate(res, rec)
    out["solve_s"] = wall
    if res.recording:
        r = res.recording
        out["recording"] = {
            k: r[k]
            for k in (
                "motion",
                "imu_bias_deg",
                "imu_bias_sigma_deg",
                "imu_sigma_deg",
                "pixel_factor",
                "focal_px",
                "sigma_focal_px",
            )
        }
        tb = truth_bias(rec, case)
        if tb is not None and r["imu_bias_deg"][0] is not None:
            b = np.array([v if v is not None else np.nan for v in r["imu_bias_deg"]])
            s = np.array([v if v is not None else np.nan for v in r["imu_bias_sigma_deg"]])
            out["recording"]["bias_z"] = ((b - np.rad2deg(tb)) / s).round(2).tolist()
            # against the offset the solved frames' IMU readings carry: the simulator's constant plus
            # the mean of its white noise over those frames (the part no estimator can separate)
            sb = sample_bias(rec, imu_variant(rec, case), [f["index"] for f in res.frames if f["status"] == "ok"])
            if sb is not None:
                out["recording"]["bias_z_sample"] = ((b - np.rad2deg(sb)) / s).round(2).tolist()
    return out


def motion_study(rec, dec):
    """A moving camera: the per-frame solve, the recording model with every LED at its frame's
    start ("static") and with each LED at its own line time ("rolling-shutter"), imu.csv as
    simulated. Per model: median and per-axis RMS error (mm) and the median reported sigma per
    axis (mm): the recording model's sigma is its Laplace covariance, the Cramer-Rao bound of the
    model that knows the motion (at the estimate, with the estimated noise levels)."""
    import occjax.geometry.recording as recording_model
    from occjax.geometry.recording import crlb_at
    from occjax.geometry.rotation import attitude_to_R_wc
    from occjax.locate import frames_to_arrays, locate_recording

    tr = rec.truth
    truth = {
        int(f): np.array([x, y, z]) for f, x, y, z in zip(tr["frame"], tr["x_m"], tr["y_m"], tr["z_m"], strict=True)
    }
    row = {int(f): k for k, f in enumerate(tr["frame"])}
    idx = frames_to_arrays(dec.frames, rec.led_positions())[0]
    R_true = np.stack(
        [
            np.asarray(attitude_to_R_wc(tr["roll_rad"][row[i]], tr["pitch_rad"][row[i]], tr["yaw_rad"][row[i]])).T
            for i in idx
        ]
    )
    C_true = np.stack([truth[int(i)] for i in idx])
    out = {}
    solve = recording_model.solve_recording
    for name, kw in (
        ("per_frame", dict(per_frame=True)),
        ("static", dict(motion="static")),
        ("rolling_shutter", dict(motion="rolling-shutter")),
    ):
        got = []
        recording_model.solve_recording = lambda *a, got=got, **k: got.append(solve(*a, **k)) or got[-1]
        try:
            res = locate_recording(rec, decoded=dec, **kw)
        finally:
            recording_model.solve_recording = solve
        # the Cramer-Rao bound of the model that knows the motion: the fit's own information at the
        # truth (poses and the simulator's IMU offsets), over the same frames
        bound = {}
        if got and name == "rolling_shutter" and not (res.recording or {}).get("set_aside"):
            b = crlb_at(got[-1], R_true, C_true, truth_bias(rec, "simulated") if rec.imu is not None else None)
            bound = {int(i): b[k] for k, i in enumerate(idx)}
        e, s, c = [], [], []
        for f in res.frames:
            if f["status"] in ("ok", "untestable") and f["position_m"] is not None and f["sigma_m"] is not None:
                e.append(np.array(f["position_m"]) - truth[f["index"]])
                s.append(f["sigma_m"])
                c.append(bound.get(f["index"], np.full(3, np.nan)))
        e, s, c = (np.array(a).reshape(-1, 3) * 1e3 for a in (e, s, c))
        out[name] = {
            "n_fixes": int(len(e)),
            "median_error_mm": float(np.median(np.linalg.norm(e, axis=1))) if len(e) else None,
            "rms_error_mm": np.sqrt(np.mean(e**2, 0)).round(3).tolist() if len(e) else None,
            "median_sigma_mm": np.median(s, 0).round(3).tolist() if len(e) else None,
            "pixel_factor": res.recording["pixel_factor"] if res.recording else None,
            "set_aside": res.recording.get("set_aside") if res.recording else None,
        }
        if bound and len(e):
            ok = np.all(np.isfinite(c), 1)
            out[name].update(
                crlb_truth_median_mm=np.median(c[ok], 0).round(3).tolist(),
                crlb_truth_rms_mm=np.sqrt(np.mean(c[ok] ** 2, 0)).round(3).tolist(),
                crlb_truth_median_norm_mm=float(np.median(np.linalg.norm(c[ok], axis=1))),
                rms_error_over_crlb=(np.sqrt(np.mean(e[ok] ** 2, 0)) / np.sqrt(np.mean(c[ok] ** 2, 0)))
                .round(3)
                .tolist(),
                coverage95_crlb=np.mean(np.abs(e[ok] / c[ok]) < 1.96, 0).round(3).tolist(),
            )
        print(f"  motion {name:16s} {out[name]}", file=sys.stderr, flush=True)
    return out


def table(results) -> str:
    """Markdown: per scenario and IMU case, median error (mm) and per-axis coverage, before/after."""
    cov = lambda c: "/".join(f"{v:.2f}" for v in c) if c else "-"
    mm = lambda v: f"{v:.2f}" if v is not None else "-"
    lines = [
        "| scenario | imu.csv | per frame: median mm | coverage x/y/z | recording: median mm | coverage x/y/z | ok frames (per frame / recording) | bias z (roll, pitch, yaw) | bias z vs the frames' own offset |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name in SCENARIOS:
        for case, row in results.get(name, {}).items():
            if case == "motion":
                continue
            p, r = row["per_frame"], row["recording"]
            bz = r.get("recording", {}).get("bias_z") if r.get("recording") else None
            bs = r.get("recording", {}).get("bias_z_sample") if r.get("recording") else None
            lines.append(
                f"| {name} | {case} | {mm(p.get('median_error_mm'))} | {cov(p.get('coverage95'))} | "
                f"{mm(r.get('median_error_mm'))} | {cov(r.get('coverage95'))} | {p['n_ok']} / {r['n_ok']} of {r['n_frames']} | "
                f"{bz if bz else '-'} | {bs if bs else '-'} |"
            )
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path)
    ap.add_argument("--only", nargs="*", default=None)
    ap.add_argument("--cases", nargs="*", default=list(IMU_CASES))
    ap.add_argument(
        "--motion", nargs="*", default=["paper-walk-1mps", "paper-walk"], help="scenarios of the motion study"
    )
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "results" / "recording_model.json")
    ap.add_argument("--max-frames", type=int, default=None, help="solve only each recording's first frames")
    ap.add_argument("--table", action="store_true", help="print the stored results as a markdown table and stop")
    a = ap.parse_args(argv)
    from occjax.io import read_recording

    results = json.loads(a.out.read_text()) if a.out.is_file() else {}
    if a.table:
        print(table(results))
        for name in SCENARIOS:
            if "motion" in results.get(name, {}):
                print(name, json.dumps(results[name]["motion"]))
        return
    if a.data is None:
        ap.error("--data is required (or --table)")
    for name in SCENARIOS:
        if a.only and name not in a.only:
            continue
        path = a.data / name
        if not (path / "decoded.json").is_file():
            print(f"{name}: no data (run recording_model_data.py)", file=sys.stderr)
            continue
        rec, dec = read_recording(path), load_decoded(path)
        if a.max_frames:
            dec.frames = dec.frames[: a.max_frames]
        results.setdefault(name, {})
        for cname in a.cases:
            case = IMU_CASES[cname]
            row = {}
            for model, pf in (("per_frame", True), ("recording", False)):
                row[model] = run_case(rec, dec, case, pf)
            results[name][cname] = row
            pr, rr = row["per_frame"], row["recording"]
            print(
                f"{name:20s} {cname:10s} per-frame {pr.get('median_error_mm', np.nan):7.3f} mm cov {pr.get('coverage95')} | "
                f"recording {rr.get('median_error_mm', np.nan):7.3f} mm cov {rr.get('coverage95')} "
                f"{rr.get('recording', {}).get('bias_z', '')}",
                file=sys.stderr,
                flush=True,
            )
            a.out.parent.mkdir(parents=True, exist_ok=True)
            a.out.write_text(json.dumps(results, indent=1))
        if name in a.motion:
            results[name]["motion"] = motion_study(rec, dec)
            a.out.write_text(json.dumps(results, indent=1))
    figure(results, ROOT / "docs" / "figures" / "recording_model_coverage.png")


BEFORE = ROOT / "docs" / "results" / "recording_model_before.json"
"""The study's results before the decoder's radial-bias fix, the lens model and the set-aside of
undetermined frames (the figure's "before")."""


def figure(results, path, before_path=BEFORE):
    """Per scenario (imu.csv as simulated) the per-axis coverage of the 95 % intervals: the
    recording model before (:data:`BEFORE`) and now, and the per-frame solve now."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [
        n
        for n in SCENARIOS
        if n in results and "simulated" in results[n] and "coverage95" in results[n]["simulated"]["recording"]
    ]
    if not names:
        return
    before = json.loads(before_path.read_text()) if before_path.is_file() else {}
    fig, ax = plt.subplots(figsize=(9, 4))
    x = np.arange(len(names))
    get = lambda res, n, model: res.get(n, {}).get("simulated", {}).get(model, {}).get("coverage95") or [np.nan] * 3
    series = (
        (results, "per_frame", "per frame (now)", "tab:red"),
        (before, "recording", "recording model (before)", "tab:gray"),
        (results, "recording", "recording model (now)", "tab:blue"),
    )
    for k, (res, model, label, c) in enumerate(series):
        cov = np.array([get(res, n, model) for n in names], float)
        for j, mk in enumerate("o^s"):
            ax.scatter(
                x + (k - 1) * 0.27 + (j - 1) * 0.06,
                cov[:, j],
                color=c,
                marker=mk,
                s=22,
                label=f"{label}" if j == 0 else None,
            )
    ax.axhspan(0.92, 0.97, color="0.85", zorder=0, label="target [0.92, 0.97]")
    ax.axhline(0.95, color="0.5", lw=0.8)
    ax.set_xticks(x, names, rotation=20, ha="right")
    ax.set_ylabel("coverage of the 95 % interval (x o, y ^, z s)")
    ax.set_ylim(0, 1.02)
    ax.legend(loc="lower left", fontsize=8)
    ax.set_title("Per-axis coverage of the reported 95 % intervals, imu.csv as simulated")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    main()

"""Position uncertainty of ``occjax locate`` with one pixel sigma for every LED vs the decoder's
per-LED centre covariance (``center_cov_px2``): how honest is the reported sigma?

For every frame with status ok and a truth position: the per-axis z = (position - truth) / sigma,
the share of |z| <= 1.96 per axis (95 % coverage; target of issue 14: [0.92, 0.97]) and the median
|error| / sigma. Recordings: ``datasets/default`` (36 frames, as shipped with its imu.csv) and a
simulated paper-walk (``occjax simulate --scenario paper-walk``), both with the IMU and without it.

Usage: OMP_NUM_THREADS=1 python scripts/centre_covariance_locate.py [--walk-frames 120]
[--out benchmarks/results/centre_covariance_locate.json]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import copy  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from occjax.decode import decode_recording  # noqa: E402
from occjax.io import read_recording  # noqa: E402
from occjax.locate import locate_recording  # noqa: E402


def coverage(res, rec) -> dict:
    """Per-axis coverage of the 95 % intervals and median |error| / sigma over ok frames."""
    truth = {
        int(f): np.array([x, y, z])
        for f, x, y, z in zip(rec.truth["frame"], rec.truth["x_m"], rec.truth["y_m"], rec.truth["z_m"], strict=True)
    }
    Z, R, E = [], [], []
    for fr in res.frames:
        if fr["status"] != "ok" or fr["sigma_m"] is None or fr["index"] not in truth:
            continue
        e = np.asarray(fr["position_m"]) - truth[fr["index"]]
        s = np.asarray(fr["sigma_m"])
        Z.append(e / s)
        R.append(np.linalg.norm(e) / np.sqrt((s * s).sum()))
        E.append(np.linalg.norm(e))
    Z = np.array(Z).reshape(-1, 3)
    n = len(Z)
    st = {}
    for f in res.frames:
        st[f["status"]] = st.get(f["status"], 0) + 1
    return {
        "n_frames": len(res.frames),
        "status_counts": st,
        "n_ok_with_truth": n,
        "coverage_95_xyz": np.mean(np.abs(Z) <= 1.96, 0).tolist() if n else None,
        "median_abs_z_xyz": np.median(np.abs(Z), 0).tolist() if n else None,
        "median_err_over_sigma": float(np.median(R)) if n else None,
        "median_error_m": float(np.median(E)) if n else None,
    }


def run(rec, label, per_led: bool, no_imu: bool) -> dict:
    if no_imu:
        rec = copy.copy(rec)
        rec.imu = None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        dec = decode_recording(rec)
        if not per_led:  # the solvers' previous noise model: one sigma for every LED
            for fr in dec.frames:
                for d in fr["leds"]:
                    d.pop("center_cov_px2", None)
        res = locate_recording(rec, decoded=dec)
    out = {"recording": label, "noise": "per-LED covariance" if per_led else "0.3 px for every LED"}
    out["imu"] = "no" if no_imu else ("yes" if rec.imu is not None else "none in recording")
    out.update(coverage(res, rec))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--walk-frames", type=int, default=120)
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/centre_covariance_locate.json"))
    args = ap.parse_args(argv)
    results = []
    with tempfile.TemporaryDirectory() as td:
        walk = Path(td) / "walk"
        cmd = [
            sys.executable,
            "-m",
            "occjax",
            "simulate",
            "--scenario",
            "paper-walk",
            "--frames",
            str(args.walk_frames),
        ]
        subprocess.run(cmd + ["--seed", "2019", "--out", str(walk)], check=True, cwd=ROOT, capture_output=True)
        for label, path in (("datasets/default", ROOT / "datasets/default"), ("paper-walk seed 2019", walk)):
            rec = read_recording(path)
            for no_imu in (False, True):
                for per_led in (False, True):
                    r = run(rec, label, per_led, no_imu)
                    results.append(r)
                    cov = r["coverage_95_xyz"]
                    print(
                        f"{label:22s} imu={r['imu']:4s} {r['noise']:22s} ok={r['n_ok_with_truth']:4d} "
                        f"cov95 xyz={np.round(cov, 3).tolist() if cov else None} "
                        f"med|e|/sigma={r['median_err_over_sigma']} med err={r['median_error_m']}",
                        flush=True,
                    )
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps({"results": results}, indent=1))


if __name__ == "__main__":
    main()

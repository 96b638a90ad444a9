"""200-trial study of the LED focal-length calibration against its CRLB.

Each trial draws a random capture set (``occjax.calibrate.identifiability.random_capture_set``:
3x3 LEDs 0.5 m apart, 2-2.5 m above the camera, roll and pitch uniform in +-tilt, yaw uniform),
projects the LED centres with ``occjax.geometry.project``, adds Gaussian noise (0.3 px) and runs
``calibrate_focal``. Reports the fraction of trials with |f - f_true| <= 3 sigma and <= 1 sigma
(reported sigma), the fraction within 0.5 % of truth, and the reported sigma vs the CRLB at
truth. Also reproduces the issue's CRLB table (+-6, +-14, +-26 deg).

    python scripts/calibrate_focal_study.py [--trials 200] [--out benchmarks/results/calibrate_focal_study.json]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import occjax  # noqa: F401  (x64)
from occjax.calibrate.errors import CalibrationError
from occjax.calibrate.focal import calibrate_focal
from occjax.calibrate.identifiability import crlb, expected_rel_sigma_f, random_capture_set


def study(trials, tilt, n_poses, sigma=0.3, f=650.0, image_size=None, seed=0, fit_pp=False):
    rng = np.random.default_rng(seed)
    err, sig, bnd, refused = [], [], [], 0
    t0 = time.perf_counter()
    for _ in range(trials):
        cs = random_capture_set(rng, n_poses, tilt, image_size=image_size, focal_px=f)
        uv = cs["uv"] + rng.normal(0, sigma, cs["uv"].shape)
        b = crlb(cs["world"], cs["rvecs"], cs["tvecs"], cs["mask"], f, cs["cx"], cs["cy"], sigma, fit_pp)
        try:
            r = calibrate_focal(
                cs["world"], uv, cs["mask"], sigma, cx=cs["cx"], cy=cs["cy"], fit_principal_point=fit_pp
            )
        except CalibrationError:
            refused += 1
            continue
        err.append(r.focal_px - f)
        sig.append(r.sigma_focal_px)
        bnd.append(b.sigma_focal_px)
    dt = time.perf_counter() - t0
    err, sig, bnd = map(np.asarray, (err, sig, bnd))
    z = np.abs(err) / sig
    return dict(
        tilt_deg=tilt,
        n_poses=n_poses,
        sigma_px=sigma,
        focal_px=f,
        image_size=image_size,
        fit_principal_point=fit_pp,
        trials=trials,
        refused=refused,
        within_3sigma=float(np.mean(z <= 3)),
        within_1sigma=float(np.mean(z <= 1)),
        within_0p5pct=float(np.mean(np.abs(err) / f <= 0.005)),
        mean_err_px=float(err.mean()),
        rms_err_px=float(np.sqrt(np.mean(err**2))),
        mean_reported_sigma_px=float(sig.mean()),
        mean_crlb_px=float(bnd.mean()),
        max_abs_rel_err=float(np.max(np.abs(err)) / f),
        seconds=dt,
    )


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--out", default="benchmarks/results/calibrate_focal_study.json")
    a = ap.parse_args()
    out = {"crlb_table": [], "studies": []}
    for mode in ("rp", "axis"):
        for tilt in (6, 14, 26):
            rel = expected_rel_sigma_f(tilt, n_designs=50, tilt_mode=mode, seed=1)
            out["crlb_table"].append(dict(tilt_deg=tilt, tilt_mode=mode, median_rel_sigma_f=rel))
            print(f"CRLB tilt +-{tilt:2d} deg ({mode:4s}): sigma_f/f = {100 * rel:.3g} %  (median of 50 designs)")
    for kw in (
        dict(tilt=25, n_poses=20),
        dict(tilt=14, n_poses=20),
        dict(tilt=25, n_poses=20, fit_pp=True),
        dict(tilt=25, n_poses=20, image_size=(800, 600)),
    ):
        s = study(a.trials, **kw)
        out["studies"].append(s)
        print(json.dumps(s))
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()

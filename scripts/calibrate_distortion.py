"""Lens distortion estimated by the LED-bundle calibration, against the truth and its own CRLB.

1. Synthetic capture sets (``--designs`` random sets of ``--poses`` tilted poses under a 3 x 3 LED
   grid, 0.3 px centre noise) seen through a phone-like lens: 756 x 1008 px portrait frame
   (``occjax.sim.scenarios.phone_camera(0.25)``), f = 725 px, k1 = -0.1 (the corner, r = 0.87, moves
   7.6 % inwards). ``calibrate_focal(fit_distortion=("k1",))`` per set: the share of sets whose k1
   is within 2 sigma of the truth, the z-score spread, and f with and without the distortion model.
2. A rendered calibration recording of the same camera (the simulator's back-projected discs,
   noise, tone beacons; ``occjax simulate``-equivalent), calibrated by the ``occjax calibrate`` CLI
   with ``--fit-distortion k1``.

Writes docs/results/calibrate_distortion.json.
"""

import argparse
import dataclasses
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from occjax.calibrate.errors import CalibrationError  # noqa: E402
from occjax.calibrate.focal import calibrate_focal  # noqa: E402
from occjax.calibrate.identifiability import led_grid, random_capture_set  # noqa: E402

W, H, F, K1, SIGMA = 756, 1008, 725.0, -0.1, 0.3
LENS = (K1, 0.0, 0.0, 0.0, 0.0)


def synthetic(n_designs, n_poses, tilt_deg):
    rows = []
    for seed in range(n_designs):
        rng = np.random.default_rng(seed)
        cs = random_capture_set(
            rng, n_poses, tilt_deg, led_grid(3, 0.5, 3.0), image_size=(W, H), focal_px=F, distortion=LENS
        )
        uv = cs["uv"] + rng.normal(0, SIGMA, cs["uv"].shape)
        row = {"seed": seed}
        try:
            r = calibrate_focal(cs["world"], uv, cs["mask"], SIGMA, image_size=(W, H), fit_distortion=("k1",))
            row.update(
                k1=r.distortion[0],
                sigma_k1=r.sigma_distortion[0],
                z_k1=(r.distortion[0] - K1) / r.sigma_distortion[0],
                f=r.focal_px,
                sigma_f=r.sigma_focal_px,
                z_f=(r.focal_px - F) / r.sigma_focal_px,
                crlb_sigma_corner_px=r.bound.sigma_corner_px,
                chi2_dof=r.chi2 / r.dof,
            )
        except CalibrationError as exc:
            row["refused"] = str(exc)[:200]
        try:
            p = calibrate_focal(cs["world"], uv, cs["mask"], SIGMA, image_size=(W, H), check=False)
            row.update(f_pinhole=p.focal_px, chi2_dof_pinhole=p.chi2 / p.dof)
        except CalibrationError as exc:
            row["pinhole_refused"] = str(exc)[:200]
        rows.append(row)
    z = np.array([r["z_k1"] for r in rows if "z_k1" in r])
    zf = np.array([r["z_f"] for r in rows if "z_f" in r])
    summary = dict(
        designs=n_designs,
        poses=n_poses,
        tilt_deg=tilt_deg,
        calibrated=int(z.size),
        k1_within_2_sigma=float(np.mean(np.abs(z) <= 2)) if z.size else None,
        z_k1_mean=float(z.mean()) if z.size else None,
        z_k1_std=float(z.std()) if z.size else None,
        z_f_std=float(zf.std()) if zf.size else None,
        median_sigma_k1=float(np.median([r["sigma_k1"] for r in rows if "sigma_k1" in r])) if z.size else None,
        median_f_error_px=float(np.median([abs(r["f"] - F) for r in rows if "f" in r])) if z.size else None,
        median_f_error_pinhole_px=float(np.median([abs(r["f_pinhole"] - F) for r in rows if "f_pinhole" in r])),
        median_chi2_dof_pinhole=float(np.median([r["chi2_dof_pinhole"] for r in rows if "chi2_dof_pinhole" in r])),
    )
    return summary, rows


def rendered(n_poses, hold, seed):
    from occjax.sim import Simulation
    from occjax.sim.scenarios import phone_camera, tone_calibration

    cam = dataclasses.replace(
        phone_camera(0.25, fps=10.0), k1=K1, k2=0.0, p1=0.0, p2=0.0, k3=0.0, cx=(W - 1) / 2, cy=(H - 1) / 2
    )
    sc = dataclasses.replace(tone_calibration(tilt_deg=25.0, hold=hold), camera=cam)
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        rec = Path(tmp) / "calib"
        t0 = time.time()
        Simulation(sc, n_poses * hold, seed).write(rec)
        out["render_s"] = time.time() - t0
        cmd = [sys.executable, "-m", "occjax", "calibrate", str(rec), "--fit-distortion", "k1", "--json", "--no-progress"]
        res = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
        out["returncode"] = res.returncode
        try:
            d = json.loads(res.stdout.strip().splitlines()[-1])
        except (json.JSONDecodeError, IndexError):
            d = {"stderr": res.stderr[-2000:]}
        out.update({k: d.get(k) for k in ("focal_px", "sigma_focal_px", "k1", "sigma_k1", "chi2", "dof", "frames_used", "crlb_sigma_corner_px", "error", "stderr")})
        if d.get("k1") is not None and d.get("sigma_k1"):
            out["z_k1"] = (d["k1"] - K1) / d["sigma_k1"]
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--designs", type=int, default=200)
    ap.add_argument("--poses", type=int, default=30)
    ap.add_argument("--tilt", type=float, default=25.0)
    ap.add_argument("--render-poses", type=int, default=30, help="0: skip the rendered recording")
    ap.add_argument("--hold", type=int, default=3)
    a = ap.parse_args()
    out = dict(width=W, height=H, focal_px=F, k1=K1, sigma_px=SIGMA)
    out["synthetic"], rows = synthetic(a.designs, a.poses, a.tilt)
    print(json.dumps(out["synthetic"]), flush=True)
    if a.render_poses:
        out["rendered"] = rendered(a.render_poses, a.hold, 7)
        print(json.dumps(out["rendered"]), flush=True)
    out["synthetic_rows"] = rows
    (ROOT / "docs/results").mkdir(parents=True, exist_ok=True)
    (ROOT / "docs/results/calibrate_distortion.json").write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()

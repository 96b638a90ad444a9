"""Lens distortion in the joint solver: Monte Carlo RMSE vs the Cramer-Rao bound on a phone-like
camera with radial distortion, focal length estimated (issue 13 acceptance: within 10 %).

Camera: 4000 x 3000 px, f = 3000 px (67 deg horizontal field of view), principal point at the
centre, OpenCV k1 = -0.1 (barrel: the image corner, r = 0.83 in normalised units, moves 6.9 %
inwards, ~ 170 px). LEDs on a ceiling 2 m above, spread over the field of view out to the corners;
1 px Gaussian noise on the LED centres, IMU roll/pitch with 0.5 deg. Per scenario (LED count,
tilt) one fixed pose and ``--trials`` noise draws; the joint solver knows the lens (from a
calibration) and estimates pose + focal. Also: the same frames solved with a pinhole model (what
``locate`` did before when f was estimated: distortion ignored), to show what the model buys.

Writes docs/results/geometry_distortion.json.
"""

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from occjax import geometry as geo  # noqa: E402
from occjax.geometry import crlb  # noqa: E402
from occjax.geometry.solve import solve_batch  # noqa: E402

W, H, F = 4000, 3000, 3000.0
CX, CY = (W - 1) / 2, (H - 1) / 2
K1 = -0.1
SIGMA, IMU_SIGMA = 1.0, np.deg2rad(0.5)
LENS = geo.RadialTangential(K1)


def scene(n, tilt, seed):
    """LEDs whose images spread over the frame (out to the corners) for a camera 2 m below."""
    rng = np.random.default_rng(seed)
    C = np.array([0.05, -0.1, 1.0])
    ang = rng.uniform(0, 2 * np.pi)
    roll, pitch, yaw = tilt * np.cos(ang), tilt * np.sin(ang), rng.uniform(-np.pi, np.pi)
    rv, tv = (np.asarray(v) for v in geo.pose_from_attitude(C, roll, pitch, yaw))
    R_wc = np.asarray(geo.attitude_to_R_wc(roll, pitch, yaw))
    # image targets on a jittered grid reaching 90 % of the half-diagonal, then back-projected to z = 3 m
    g = np.array([[x, y] for x in (-1, 0, 1) for y in (-1, 0, 1)], float)[[0, 8, 2, 6, 4, 1, 7, 3, 5]][:n]
    uv_t = np.c_[CX + g[:, 0] * 0.9 * CX, CY + g[:, 1] * 0.9 * CY] + rng.normal(0, 20, (n, 2))
    rays = np.c_[np.asarray(geo.normalised_rays(uv_t, geo.pinhole(F, CX, CY, distortion=LENS))), np.ones(n)] @ R_wc.T
    leds = C + rays * ((3.0 - C[2]) / rays[:, 2])[:, None]
    uv = np.asarray(geo.project(leds, rv, tv, geo.pinhole(F, CX, CY, distortion=LENS)))
    return leds, uv, C, rv, (roll, pitch)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=1000)
    a = ap.parse_args()
    T = a.trials
    rows = []
    for n, tilt in ((4, 0.1), (4, 0.35), (6, 0.2), (9, 0.1), (9, 0.35)):
        t0 = time.time()
        leds, uv, C, rv, rp = scene(n, tilt, seed=n * 10 + int(tilt * 100))
        corner = float(np.max(np.linalg.norm(uv - np.asarray(geo.project(leds, rv, -np.asarray(geo.so3_exp(rv)) @ C, geo.pinhole(F, CX, CY))), axis=1)))
        rng = np.random.default_rng(1)
        uvn = uv[None] + rng.normal(0, SIGMA, (T,) + uv.shape)
        rpn = np.asarray(rp)[None] + rng.normal(0, IMU_SIGMA, (T, 2))
        kw = dict(cx=CX, cy=CY, pixel_sigma=SIGMA, imu_rp=rpn, imu_sigma_rad=IMU_SIGMA, first_pass_steps=30)
        row = dict(n_leds=n, tilt_rad=tilt, trials=T, max_distortion_px=corner)
        fim = crlb.fisher_information(
            C, rv, F, leds, cx=CX, cy=CY, distortion=LENS, pixel_sigma=SIGMA, imu_sigma=IMU_SIGMA, estimate_focal=True
        )
        crlb_rmse = float(np.sqrt(np.trace(np.asarray(crlb.crlb(fim))[3:6, 3:6])))
        for label, lens in (("distortion_modelled", LENS), ("pinhole_model", None)):
            sol = solve_batch(uvn, leds, focal_px=None, distortion=lens, **kw)
            ok = np.asarray(sol.status) == 0
            err = np.asarray(sol.position_m) - C
            rmse = float(np.sqrt(np.mean(np.sum(err[ok] ** 2, 1)))) if ok.any() else None
            row[label] = dict(
                rmse_m=rmse,
                ratio=rmse / crlb_rmse if rmse is not None else None,
                ok_fraction=float(ok.mean()),
                median_err_m=float(np.median(np.linalg.norm(err[ok], axis=1))) if ok.any() else None,
                focal_rmse_px=float(np.sqrt(np.mean((np.asarray(sol.focal_px)[ok] - F) ** 2))) if ok.any() else None,
                median_rms_px=float(np.median(np.asarray(sol.rms_px)[ok])) if ok.any() else None,
            )
        row["crlb_rmse_m"] = crlb_rmse
        row["seconds"] = time.time() - t0
        print(json.dumps(row), flush=True)
        rows.append(row)
    out = dict(width=W, height=H, focal_px=F, k1=K1, pixel_sigma=SIGMA, imu_sigma_rad=IMU_SIGMA, scenarios=rows)
    (ROOT / "docs/results").mkdir(parents=True, exist_ok=True)
    (ROOT / "docs/results/geometry_distortion.json").write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()

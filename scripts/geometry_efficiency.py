"""Statistical efficiency: Monte Carlo RMSE of the joint solver vs the Cramer-Rao bound, per scenario,
with the paper pipeline beside it.

Scenario = (distance to LED plane, LED count, tilt); one fixed true pose per scenario, ``--trials``
noise draws (0.5 px on LED centres, 0.5 deg on gyroscope roll/pitch). Joint solver: focal estimated
with IMU priors, and focal known. CRLB: occjax.geometry.crlb (Fisher information of the same model).
Paper pipeline: focal known, noisy roll/pitch; variants "paper" (as printed) and "rectified".
Writes docs/results/geometry_efficiency.json and docs/figures/geometry_efficiency.png.
"""

import argparse
import itertools
import json
import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from occjax import geometry as cam  # noqa: E402
from occjax.geometry import crlb  # noqa: E402
from occjax.geometry.paper_pipeline import paper_pipeline_batch  # noqa: E402
from occjax.geometry.solve import solve_batch  # noqa: E402

F, CX, CY = 600.0, 400.0, 300.0
SIGMA, IMU_SIGMA = 0.5, np.deg2rad(0.5)
N_MAX = 8


def scene(distance, n, tilt, seed):
    rng = np.random.default_rng(seed)
    # LEDs on a ceiling grid (z = 3 m) inside the field of view
    g = np.array([[x, y] for x in (-1, 0, 1) for y in (-1, 0, 1)], float)[[0, 8, 2, 6, 1, 7, 3, 5, 4]]
    xy = g[:n] * 0.45 * distance + rng.normal(0, 0.05, (n, 2))
    leds = np.c_[xy, np.full(n, 3.0)]
    C = np.array([0.1, -0.05, 3.0 - distance])
    ang = rng.uniform(0, 2 * np.pi)
    roll, pitch = tilt * np.cos(ang), tilt * np.sin(ang)
    yaw = rng.uniform(-np.pi, np.pi)
    rv, tv = (np.asarray(v) for v in cam.pose_from_attitude(C, roll, pitch, yaw))
    uv = np.asarray(cam.project(leds, rv, tv, cam.pinhole(F, CX, CY)))
    return leds, uv, C, rv, (roll, pitch)


def pad(x, n):
    out = np.zeros((n,) + x.shape[1:])
    out[: len(x)] = x
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=1000)
    a = ap.parse_args()
    T = a.trials
    rows = []
    for distance, n, tilt in itertools.product((1.5, 2.5), (4, 8), (0.1, 0.35)):
        t0 = time.time()
        leds, uv, C, rv, rp = scene(distance, n, tilt, seed=int(distance * 10 + n * 100 + tilt * 1000))
        rng = np.random.default_rng(1)
        uvn = uv[None] + rng.normal(0, SIGMA, (T,) + uv.shape)
        rpn = np.asarray(rp)[None] + rng.normal(0, IMU_SIGMA, (T, 2))
        m = np.arange(N_MAX) < n
        U = np.stack([pad(u, N_MAX) for u in uvn])
        L = pad(leds, N_MAX)
        kw = dict(cx=CX, cy=CY, pixel_sigma=SIGMA, imu_rp=rpn, imu_sigma_rad=IMU_SIGMA, first_pass_steps=30)
        row = dict(distance_m=distance, n_leds=n, tilt_rad=tilt, trials=T)
        for label, fk in (("focal_estimated", None), ("focal_known", F)):
            sol = solve_batch(U, L, np.broadcast_to(m, (T, N_MAX)), focal_px=fk, **kw)
            ok = np.asarray(sol.status) == 0
            err = np.asarray(sol.position_m) - C
            fim = crlb.fisher_information(
                C, rv, F, leds, cx=CX, cy=CY, pixel_sigma=SIGMA, imu_sigma=IMU_SIGMA, estimate_focal=fk is None
            )
            bound = np.asarray(crlb.crlb(fim))
            rmse = float(np.sqrt(np.mean(np.sum(err[ok] ** 2, 1))))
            crlb_rmse = float(np.sqrt(np.trace(bound[3:6, 3:6])))
            lap = float(np.sqrt(np.mean(np.trace(np.asarray(sol.cov)[ok][:, 3:6, 3:6], axis1=1, axis2=2))))
            row[label] = dict(
                rmse_m=rmse,
                crlb_rmse_m=crlb_rmse,
                ratio=rmse / crlb_rmse,
                laplace_rmse_m=lap,
                ok_fraction=float(ok.mean()),
                median_err_m=float(np.median(np.linalg.norm(err[ok], axis=1))),
            )
            if fk is None:
                fe = np.asarray(sol.focal_px)[ok] - F
                row[label]["focal_rmse_px"] = float(np.sqrt(np.mean(fe**2)))
                row[label]["focal_crlb_px"] = float(np.sqrt(bound[6, 6]))
                row[label]["corr_f_tz_crlb"] = float(crlb.f_tz_correlation(bound, C, rv))
        for variant in ("paper", "rectified"):
            pr = paper_pipeline_batch(
                uvn,
                leds,
                None,
                F,
                rpn[:, 0],
                rpn[:, 1],
                CX,
                CY,
                variant=variant,
                weights="propagated",
                pixel_sigma=SIGMA,
            )
            ok = np.asarray(pr.status) == 0
            e = np.asarray(pr.position_m)[ok] - C
            row[f"paper_pipeline_{variant}"] = dict(
                rmse_m=float(np.sqrt(np.mean(np.sum(e**2, 1)))) if ok.any() else None,
                median_err_m=float(np.median(np.linalg.norm(e, axis=1))) if ok.any() else None,
                ok_fraction=float(ok.mean()),
            )
        row["seconds"] = time.time() - t0
        print(json.dumps(row), flush=True)
        rows.append(row)
    out = dict(pixel_sigma=SIGMA, imu_sigma_rad=IMU_SIGMA, focal_px=F, scenarios=rows)
    (ROOT / "docs/results").mkdir(parents=True, exist_ok=True)
    (ROOT / "docs/results/geometry_efficiency.json").write_text(json.dumps(out, indent=2))
    fig, ax = plt.subplots(figsize=(8, 4))
    lab = [f"d={r['distance_m']}\nN={r['n_leds']}\nt={r['tilt_rad']}" for r in rows]
    x = np.arange(len(rows))
    ax.bar(x - 0.3, [r["focal_estimated"]["crlb_rmse_m"] * 100 for r in rows], 0.2, label="CRLB (f est.)")
    ax.bar(x - 0.1, [r["focal_estimated"]["rmse_m"] * 100 for r in rows], 0.2, label="joint MC (f est.)")
    ax.bar(x + 0.1, [r["focal_known"]["rmse_m"] * 100 for r in rows], 0.2, label="joint MC (f known)")
    ax.bar(
        x + 0.3,
        [(r["paper_pipeline_rectified"]["rmse_m"] or np.nan) * 100 for r in rows],
        0.2,
        label="paper, rectified",
    )
    ax.set_xticks(x, lab, fontsize=7)
    ax.set_ylabel("3D position RMSE (cm)")
    ax.set_yscale("log")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(ROOT / "docs/figures/geometry_efficiency.png", dpi=120)


if __name__ == "__main__":
    main()

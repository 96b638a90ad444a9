"""Focal length vs depth (t_z) degeneracy with coplanar ceiling LEDs, and what breaks it.

From the Fisher information of the joint model (occjax.geometry.crlb): correlation corr(f, t_z) of the CRLB
covariance, sigma_f and sigma_depth, over random poses (median over poses), for: tilt, LED count,
gyroscope priors, a focal prior, several frames sharing f. A Monte Carlo check of the correlation
(joint solver, 1000 trials) for one case. 0.5 px noise on LED centres.
Writes docs/results/geometry_degeneracy.json and docs/figures/geometry_degeneracy.png.
"""

import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from occjax import geometry as cam  # noqa: E402
from occjax.geometry import crlb  # noqa: E402
from occjax.geometry.solve import solve_batch  # noqa: E402

F, CX, CY, SIGMA = 600.0, 400.0, 300.0, 0.5
POSES = 100


def pose(rng, tilt, distance=2.0):
    C = np.array([*rng.uniform(-0.3, 0.3, 2), 3.0 - distance])
    ang = rng.uniform(0, 2 * np.pi)
    t = rng.uniform(0, tilt) if tilt > 0 else 0.0
    rv, _ = cam.pose_from_attitude(C, t * np.cos(ang), t * np.sin(ang), rng.uniform(-np.pi, np.pi))
    return C, np.asarray(rv)


def leds_for(rng, n, distance=2.0):
    return np.c_[rng.uniform(-0.45, 0.45, (n, 2)) * distance, np.full(n, 3.0)]


def stats(rng, n=4, tilt=0.1, imu=None, fprior=None, frames=1, distance=2.0):
    corr, sf, sd = [], [], []
    for _ in range(POSES):
        leds = leds_for(rng, n, distance)
        fims, poses = [], []
        for _ in range(frames):
            C, rv = pose(rng, tilt, distance)
            fims.append(
                np.asarray(
                    crlb.fisher_information(
                        C,
                        rv,
                        F,
                        leds,
                        cx=CX,
                        cy=CY,
                        pixel_sigma=SIGMA,
                        imu_sigma=imu,
                        focal_prior_sigma=fprior if not poses else None,
                    )
                )
            )
            poses.append((C, rv))
        J = crlb.multi_frame_fim(np.stack(fims), 1) if frames > 1 else fims[0]
        d = np.sqrt(np.diag(J))
        if np.linalg.cond(J / d[:, None] / d[None, :]) > 1e14:  # f-depth direction unobservable
            corr.append(1.0)
            sf.append(np.inf)
            sd.append(np.inf)
            continue
        cov = np.linalg.inv(J / d[:, None] / d[None, :]) / d[:, None] / d[None, :]
        idx = np.r_[0:6, cov.shape[0] - 1]
        sub = cov[np.ix_(idx, idx)]
        C, rv = poses[0]
        corr.append(abs(float(crlb.f_tz_correlation(sub, C, rv))))
        sf.append(np.sqrt(sub[6, 6]))
        sd.append(np.sqrt(sub[5, 5]))
    return dict(
        median_abs_corr_f_tz=float(np.median(corr)),
        median_sigma_f_px=float(np.median(sf)),
        median_sigma_depth_m=float(np.median(sd)),
        unobservable_fraction=float(np.mean(np.isinf(sf))),
    )


def main():
    rng = np.random.default_rng(0)
    out = {"pixel_sigma": SIGMA, "focal_px": F, "distance_m": 2.0, "poses_per_case": POSES}
    out["probe_4leds_tilt_le_0.1"] = stats(rng, 4, 0.1)
    out["vs_tilt"] = {str(t): stats(rng, 4, t) for t in (0.0, 0.02, 0.05, 0.1, 0.2, 0.35, 0.5)}
    out["vs_leds"] = {str(n): stats(rng, n, 0.1) for n in (4, 6, 9, 16, 25)}
    out["imu_prior"] = {str(s): stats(rng, 4, 0.1, imu=np.deg2rad(s)) for s in (2.0, 0.5, 0.1)}
    out["focal_prior"] = {str(p): stats(rng, 4, 0.1, fprior=p * F) for p in (0.05, 0.02, 0.01)}
    out["frames"] = {str(k): stats(rng, 4, 0.1, frames=k) for k in (1, 2, 4, 8)}
    out["frames_with_imu_0.5deg"] = {str(k): stats(rng, 4, 0.1, imu=np.deg2rad(0.5), frames=k) for k in (1, 2, 4, 8)}
    # Monte Carlo check of the correlation for one pose (joint solver, focal free, no priors)
    r2 = np.random.default_rng(5)
    leds = leds_for(r2, 4)
    C = np.array([0.1, -0.1, 1.0])
    rv, tv = (np.asarray(v) for v in cam.pose_from_attitude(C, 0.25, -0.2, 0.3))
    uv = np.asarray(cam.project(leds, rv, tv, cam.pinhole(F, CX, CY)))
    T = 1000
    U = uv[None] + r2.normal(0, SIGMA, (T,) + uv.shape)
    sol = solve_batch(U, leds, cx=CX, cy=CY, pixel_sigma=SIGMA, focal_init_px=F, first_pass_steps=30)
    ok = np.asarray(sol.status) == 0
    mc_corr = float(np.corrcoef(np.asarray(sol.focal_px)[ok], np.asarray(sol.tvec)[ok, 2])[0, 1])
    fim = crlb.fisher_information(C, rv, F, leds, cx=CX, cy=CY, pixel_sigma=SIGMA)
    out["mc_check"] = dict(
        tilt_rad=float(np.hypot(0.25, 0.2)),
        trials=T,
        ok_fraction=float(ok.mean()),
        mc_corr_f_tz=mc_corr,
        crlb_corr_f_tz=float(crlb.f_tz_correlation(np.asarray(crlb.crlb(fim)), C, rv)),
    )
    (ROOT / "docs/results/geometry_degeneracy.json").write_text(json.dumps(out, indent=2))
    print(json.dumps(out, indent=1))
    plot(out)


def plot(out, path=ROOT / "docs/figures/geometry_degeneracy.png"):
    """The figure (returned and written to ``path``). Top row 1 - |corr(f, t_z)| on a log axis (|corr| itself is 0.99999..., unreadable); bottom
    row the CRLB sigma_f with each focal prior's sigma_f as a labelled line."""
    fig, axs = plt.subplots(2, 3, figsize=(11, 6.2), sharex="col", layout="constrained")
    groups = [
        ("vs_tilt", "max tilt (rad), 4 LEDs", float, None),
        ("vs_leds", "LEDs (tilt <= 0.1 rad)", int, None),
        ("frames", "frames sharing f (4 LEDs, tilt <= 0.1)", int, "frames_with_imu_0.5deg"),
    ]
    for j, (key, label, conv, extra) in enumerate(groups):
        for name, lab, mk in ((key, "no priors", "o-"), (extra, "IMU 0.5 deg", "s-")):
            if name is None:
                continue
            x = [conv(k) for k in out[name]]
            one_minus = [1 - v["median_abs_corr_f_tz"] for v in out[name].values()]
            one_minus = [d if d > 0 else np.nan for d in one_minus]  # |corr| = 1: singular (the level camera)
            axs[0, j].semilogy(x, one_minus, mk, label=lab)
            axs[1, j].semilogy(x, [v["median_sigma_f_px"] for v in out[name].values()], mk, label=lab)
        axs[1, j].set_xlabel(label)
        for i in (0, 1):
            axs[i, j].grid(alpha=0.3)
    for rel, v in out["focal_prior"].items():
        s = v["median_sigma_f_px"]
        axs[1, 0].axhline(s, color="gray", lw=0.6, ls=":")
        axs[1, 0].annotate(
            f"focal prior {100 * float(rel):g} %",
            (1, s),
            xycoords=("axes fraction", "data"),
            ha="right",
            va="bottom",
            fontsize=7,
            color="0.35",
        )
    axs[0, 0].set_ylabel("1 - median |corr(f, t_z)|\n(level camera: |corr| = 1, not drawn)")
    axs[1, 0].set_ylabel("median CRLB sigma_f (px)")
    axs[0, 2].legend()
    fig.suptitle(
        f"f-depth degeneracy, f = {out['focal_px']:g} px, {out['distance_m']:g} m, {out['pixel_sigma']:g} px centres"
    )
    fig.savefig(path, dpi=120)
    return fig


if __name__ == "__main__":
    if "--plot-only" in sys.argv:
        plot(json.loads((ROOT / "docs/results/geometry_degeneracy.json").read_text()))
    else:
        main()

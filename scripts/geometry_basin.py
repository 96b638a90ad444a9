"""Basin of convergence of the joint solver: success rate from random starts, and of the closed-form init.

Scenes: 6 ceiling LEDs (or 4), camera 1.5-2.5 m below, tilt <= 0.3 rad, any yaw, 0.5 px noise,
focal estimated, with and without gyroscope priors (0.5 deg). Reference solution: LM started at the
truth. Success: status ok and position within 1 mm of the reference. Starts: the closed-form init
(occjax.geometry.pose_init: homography / tilt-compensated similarity, no truth used) and the truth perturbed
by a rotation of angle theta (random axis), a position offset of frac x distance (random direction)
and a focal factor exp(N(0, s)).
Writes docs/results/geometry_basin.json and docs/figures/geometry_basin.png.
"""

import json
import sys
from pathlib import Path

import jax
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from occjax import geometry as cam  # noqa: E402
from occjax.geometry.solve import problem, solve_batch  # noqa: E402

F, CX, CY, SIGMA, IMU = 600.0, 400.0, 300.0, 0.5, np.deg2rad(0.5)
LEVELS = [(5, 0.05, 0.05), (15, 0.15, 0.1), (30, 0.3, 0.2), (45, 0.5, 0.3), (60, 0.75, 0.4), (90, 1.0, 0.5)]
B = 500


def scenes(n, rng):
    leds = np.concatenate([rng.uniform(-1.0, 1.0, (B, n, 2)), np.full((B, n, 1), 3.0)], -1)
    dist = rng.uniform(1.5, 2.5, B)
    C = np.c_[rng.uniform(-0.3, 0.3, (B, 2)), 3.0 - dist]
    rp = rng.uniform(-0.3, 0.3, (B, 2))
    rv, tv = cam.pose_from_attitude(C, rp[:, 0], rp[:, 1], rng.uniform(-np.pi, np.pi, B))
    rv, tv = np.asarray(rv), np.asarray(tv)
    uv = np.stack([np.asarray(cam.project(leds[b], rv[b], tv[b], cam.pinhole(F, CX, CY))) for b in range(B)])
    uv = uv + rng.normal(0, SIGMA, uv.shape)
    rpn = rp + rng.normal(0, IMU, rp.shape)
    return leds, uv, C, rv, rpn, dist


def rand_rot(rng, deg):
    ax = rng.normal(size=(B, 3))
    ax /= np.linalg.norm(ax, axis=1, keepdims=True)
    return np.asarray(cam.so3_exp(ax * np.deg2rad(deg)))


def main():
    rng = np.random.default_rng(0)
    out = {"trials_per_point": B, "levels": LEVELS, "cases": {}}
    for n in (6, 4):
        for use_imu in (True, False):
            leds, uv, C, rv, rpn, dist = scenes(n, rng)
            kw = dict(cx=CX, cy=CY, pixel_sigma=SIGMA, imu_rp=rpn if use_imu else None, imu_sigma_rad=IMU)
            obs, camera, js = problem(uv, leds, **kw)
            from_start = jax.jit(jax.vmap(js.solve_from))
            Rt = np.asarray(cam.so3_exp(rv))
            ref = from_start(obs, camera, Rt, C, np.full(B, F))
            ref_ok = np.asarray(ref.status) == 0
            refp = np.asarray(ref.position_m)

            def success(sol, refp=refp):
                return (np.asarray(sol.status) == 0) & (
                    np.linalg.norm(np.asarray(sol.position_m) - refp, axis=1) < 1e-3
                )

            init = solve_batch(uv, leds, **kw)
            case = {"reference_ok": float(ref_ok.mean()), "closed_form_init": float(success(init)[ref_ok].mean())}
            rates = []
            for deg, frac, fs in LEVELS:
                R0 = np.einsum("bij,bjk->bik", rand_rot(rng, deg), Rt)
                d = rng.normal(size=(B, 3))
                d /= np.linalg.norm(d, axis=1, keepdims=True)
                C0 = C + d * (frac * dist)[:, None]
                f0 = F * np.exp(rng.normal(0, fs, B))
                sol = from_start(obs, camera, R0, C0, f0)
                rates.append(float(success(sol)[ref_ok].mean()))
            case["random_start_success"] = rates
            name = f"{n}_leds_{'imu' if use_imu else 'no_imu'}"
            out["cases"][name] = case
            print(name, case, flush=True)
    (ROOT / "docs/results/geometry_basin.json").write_text(json.dumps(out, indent=2))
    fig, ax = plt.subplots(figsize=(6, 4))
    for name, c in out["cases"].items():
        ax.plot(
            [lv[0] for lv in LEVELS],
            c["random_start_success"],
            "o-",
            label=f"{name} (init {c['closed_form_init']:.3f})",
        )
    ax.set_xlabel("start perturbation: rotation deg (position 0.05..1 x distance, focal 5..50 %)")
    ax.set_ylabel("success rate")
    ax.set_ylim(0, 1.02)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(ROOT / "docs/figures/geometry_basin.png", dpi=120)


if __name__ == "__main__":
    main()

"""Is the sigma of a fix repaired by freeing the focal length honest? (issue 12, fault "focal 3x, no
camera.fx", ``--per-frame``, datasets/default.)

``occjax locate --per-frame --focal-px 1950`` on datasets/default without its camera.fx: most frames
are ``unverified`` (focal untested), a few tilted ones are repaired by the free-focal hypothesis
(``rejected_priors: ["focal"]``) and come out ``ok`` up to 1.6 m off. For each repaired frame this
prints its error, sigma and error / sigma, then a Monte Carlo of the same solve under the model's
own assumptions: the frame's LEDs projected (cv2.projectPoints) from its true pose with the true
focal length, plus Gaussian noise with the decoder's centre covariances of that frame, the IMU
roll/pitch at the truth plus N(0, 0.5 deg); each draw solved with the focal free, as the
hypothesis does. Honest sigma: the draws' errors are within the reported sigmas as a Gaussian's
would be (share beyond 5 sigma ~ 0, the spread of (estimate - truth) / sigma ~ 1), and the real
frame's error is not an outlier among them.

    nice -n 10 python scripts/focal_repair_sigma.py [--draws 200]

Writes docs/results/focal_repair_sigma.json.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))
OUT = ROOT / "docs" / "results" / "focal_repair_sigma.json"


def main(argv=None):
    import cv2
    import model_check_faults as mcf

    from occjax import locate as L

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--draws", type=int, default=200)
    a = ap.parse_args(argv)
    rec = mcf.recording("paper-table3", 36, 2019)
    dec = mcf.decoded(rec, "paper-table3", 36, 2019)
    fx = float(rec.camera["fx"])
    r = copy.deepcopy(rec)
    r.camera = {k: v for k, v in r.camera.items() if k not in ("fx", "fy")}
    res = L.locate_recording(r, decoded=dec, per_frame=True, focal_px=3 * fx)
    poses = mcf._truth_poses(rec)
    truth = {int(f): np.array([x, y, z]) for f, x, y, z in zip(rec.truth["frame"], rec.truth["x_m"], rec.truth["y_m"], rec.truth["z_m"], strict=True)}  # fmt: skip
    rp_true = {int(f): (ro, pi) for f, ro, pi in zip(rec.truth["frame"], rec.truth["roll_rad"], rec.truth["pitch_rad"], strict=True)}  # fmt: skip
    led_map = rec.led_positions()
    idx, pts, world, mask, ids = L.frames_to_arrays(dec.frames, led_map)
    cov = L.centre_covariances(dec.frames, ids, pts.shape[1])
    intr = L.resolve_intrinsics(r, 3 * fx)
    free = dataclasses.replace(intr, focal_px=None)
    K = np.array([[fx, 0, intr.cx], [0, fx, intr.cy], [0, 0, 1.0]])
    rng = np.random.default_rng(0)
    statuses = {}
    for f in res.frames:
        statuses[f["status"]] = statuses.get(f["status"], 0) + 1
    rows = []
    for f in res.frames:
        if f["status"] != "ok" or "focal" not in (f["rejected_priors"] or []):
            continue
        i = f["index"]
        k = int(np.flatnonzero(idx == i)[0])
        e = np.asarray(f["position_m"]) - truth[i]
        s = np.asarray(f["sigma_m"])
        # Monte Carlo of the free-focal solve of this frame's LEDs under the model's own noise
        m = mask[k]
        rv, tv = poses[i]
        uv0, _ = cv2.projectPoints(world[k][m], np.asarray(rv, float), np.asarray(tv, float), K, np.zeros(5))
        uv0 = uv0.reshape(-1, 2)
        n = a.draws
        P = np.zeros((n,) + pts.shape[1:])
        Lc = np.linalg.cholesky(cov[k][m])
        P[:, m] = uv0 + np.einsum("lab,nlb->nla", Lc, rng.standard_normal((n, m.sum(), 2)))
        W = np.broadcast_to(world[k], (n,) + world.shape[1:]).copy()
        M = np.broadcast_to(mask[k], (n,) + mask.shape[1:]).copy()
        RP = np.asarray(rp_true[i]) + L.DEFAULT_IMU_SIGMA_RAD * rng.standard_normal((n, 2))
        SG = np.full(n, L.DEFAULT_IMU_SIGMA_RAD)
        C = np.broadcast_to(cov[k], (n,) + cov.shape[1:]).copy()
        sol = L.solve_frames(P, W, M, free, RP, SG, "joint", C)
        good = np.asarray(sol["status"], dtype=object) == "ok"
        z = (sol["position"][good] - truth[i]) / sol["sigma"][good]
        err = np.linalg.norm(sol["position"][good] - truth[i], axis=1)
        sig = np.linalg.norm(sol["sigma"][good], axis=1)
        row = {
            "frame": i,
            "leds": int(m.sum()),
            "error_m": float(np.linalg.norm(e)),
            "sigma_m": s.tolist(),
            "z": (e / s).tolist(),
            "error_over_sigma_norm": float(np.linalg.norm(e) / np.linalg.norm(s)),
            "focal_px": f["focal_px"],
            "p_value": f["p_value"],
            "mc_draws_ok": int(good.sum()),
            "mc_z_sd": np.std(z, 0).tolist(),
            "mc_z_robust_sd": (1.4826 * np.median(np.abs(z - np.median(z, 0)), 0)).tolist(),
            "mc_share_beyond_5_sigma": float(np.mean(err > 5 * sig)),
            "mc_share_beyond_3_sigma_any_axis": float(np.mean(np.any(np.abs(z) > 3, 1))),
            "mc_error_median_m": float(np.median(err)),
            "mc_error_p95_m": float(np.percentile(err, 95)),
            "mc_sigma_median_m": float(np.median(sig)),
            "mc_rank_of_real_error": float(np.mean(err < np.linalg.norm(e))),
        }
        rows.append(row)
        print(
            json.dumps({k2: (np.round(v, 3).tolist() if isinstance(v, list) else v) for k2, v in row.items()}),
            flush=True,
        )
    out = {"statuses": statuses, "repaired": rows, "draws": a.draws}
    OUT.write_text(json.dumps(out, indent=1))
    print(f"statuses {statuses}; wrote {OUT}")


if __name__ == "__main__":
    main()

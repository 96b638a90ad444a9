"""False-alarm rate of the model check on clean renders, and what it says about the noise model.

For each clean scenario (rendered once into benchmarks/data/model_check/, as
scripts/model_check_faults.py does), every decoded frame is solved (locate's solver) and checked
(occjax.geometry.check) with no hypothesis search, under noise models:

- ``default``: locate's assumption (0.3 px per centre, the recording's IMU with sigma 0.5 deg);
- ``true px``: the pixel sigma the decoder actually achieved (rms of decoded minus true centres,
  from truth_leds.csv), the recording's IMU;
- ``true px, no IMU``: the same without the IMU;
- ``true px, unbiased IMU``: the IMU replaced by the true attitude + N(0, 0.5 deg), the model
  the solver assumes.

When the model is right the p-values are uniform (KS test) and the share of frames flagged is
alpha (1e-3; also reported at 0.05 to have counts). Writes docs/results/model_check_false_alarms.json.
"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

from model_check_faults import SCENARIOS, recording  # noqa: E402

OUT = ROOT / "docs" / "results" / "model_check_false_alarms.json"


def centre_errors(rec, dec):
    """Decoded minus true image-disc centre (px), per decoded LED matched to its truth row."""
    truth = {}
    with open(Path(rec.path) / "truth_leds.csv", newline="") as f:
        for r in csv.DictReader(f):
            if r["kind"] != "reflection" and r["visible"] == "1":
                truth.setdefault(int(r["frame"]), []).append((float(r["ellipse_u_px"]), float(r["ellipse_v_px"])))
    out, cov = [], []
    for fr in dec.frames:
        t = np.array(truth.get(fr["index"], []))
        for d in fr["leds"]:
            if d.get("id") is None or t.size == 0:
                continue
            c = np.array(d["center_px"])
            j = np.argmin(np.linalg.norm(t - c, axis=1))
            if np.linalg.norm(t[j] - c) < 3.0:
                out.append(c - t[j])
                cov.append(np.asarray(d.get("center_cov_px2", np.full((2, 2), np.nan)), float))
    return np.array(out).reshape(-1, 2), np.array(cov).reshape(-1, 2, 2)


def decoder_covariance_fit(err, cov):
    """Mean of ``e^T cov^-1 e / 2`` over the centres with a decoder covariance (1 when the decoder's
    ``center_cov_px2`` is right; > 1: it is too small), its count, and the share above the 99.9 %
    point of chi-square(2) (0.001 when right)."""
    ok = np.all(np.isfinite(cov), (1, 2))
    if not ok.any():
        return {"n": 0, "mean_chi2_per_dof": None, "share_above_999": None}
    e, c = err[ok], cov[ok]
    q = np.einsum("ni,ni->n", e, np.linalg.solve(c, e[..., None])[..., 0])
    return {
        "n": int(ok.sum()),
        "mean_chi2_per_dof": float(np.mean(q) / 2),
        "share_above_999": float(np.mean(q > 13.8155)),
    }


def base_checks(rec, dec, pixel_sigma, imu_rp=None, imu_sigma_rad=None, use_imu=True):
    from occjax.geometry.check import check_solutions, observations
    from occjax.locate import _imu_for, _undistort, frames_to_arrays, resolve_intrinsics, solve_frames

    intr = resolve_intrinsics(rec)
    idx, pts, world, mask, ids = frames_to_arrays(dec.frames, rec.led_positions())
    pts = _undistort(pts, mask, rec, intr, [])
    rp, sg = _imu_for(rec, idx)
    if imu_rp is not None:
        rp, sg = imu_rp[idx], np.full(len(idx), imu_sigma_rad)
    if not use_imu:
        sg = np.full(len(idx), np.inf)
    sol = solve_frames(pts, world, mask, intr, rp, sg, pixel_sigma=pixel_sigma)
    obs = observations(pts, world, mask, pixel_sigma, rp, sg)
    chk, _ = check_solutions(sol["position"], sol["rvec"], sol["focal"], sol["cx"], sol["cy"], obs)
    ok = (np.asarray(sol["status"]) == "ok") & (chk.dof > 0)
    return chk.p_value[ok], chk.imu_p[ok], chk.passed[ok]


def summary(p, imu_p, passed):
    from scipy import stats

    n = len(p)
    return {
        "n_frames": n,
        "flagged_at_1e-3": float(np.mean(~passed)) if n else None,
        "p_below_0.05": float(np.mean(p < 0.05)) if n else None,
        "imu_p_below_0.05": float(np.mean(imu_p[np.isfinite(imu_p)] < 0.05)) if np.isfinite(imu_p).any() else None,
        "p_median": float(np.median(p)) if n else None,
        "ks_uniform_p": float(stats.kstest(p, "uniform").pvalue) if n > 5 else None,
    }


def main():
    from occjax.decode import decode_recording

    rng = np.random.default_rng(0)
    results = []
    for name, frames, seed in SCENARIOS:
        rec = recording(name, frames, seed)
        dec = decode_recording(rec)
        err, cov = centre_errors(rec, dec)
        sigma = float(np.sqrt(np.mean(err**2))) if err.size else 0.3
        row = {"scenario": name, "centre_error_rms_px": sigma, "n_centres": len(err)}
        row["decoder covariance"] = decoder_covariance_fit(err, cov)
        row["default"] = summary(*base_checks(rec, dec, 0.3))
        row["true px"] = summary(*base_checks(rec, dec, sigma))
        row["true px, no IMU"] = summary(*base_checks(rec, dec, sigma, use_imu=False))
        if rec.truth is not None and "roll_rad" in rec.truth.dtype.names:
            n = int(np.max(rec.truth["frame"])) + 1
            rp = np.zeros((n, 2))
            rp[np.asarray(rec.truth["frame"], int)] = np.stack([rec.truth["roll_rad"], rec.truth["pitch_rad"]], -1)
            rp += rng.normal(0, np.deg2rad(0.5), rp.shape)
            row["true px, unbiased IMU"] = summary(*base_checks(rec, dec, sigma, rp, np.deg2rad(0.5)))
        print(json.dumps(row), flush=True)
        results.append(row)
    OUT.write_text(json.dumps({"scenarios": SCENARIOS, "results": results}, indent=1) + "\n")
    print(table(results))


def table(results) -> str:
    keys = ["default", "true px", "true px, no IMU", "true px, unbiased IMU"]
    lines = [
        "| scenario | centre rms px | decoder cov: chi2/dof / > 99.9 % | "
        + " | ".join(f"{k}: flagged / p<0.05 / KS p" for k in keys)
        + " |",
        "|---|---|---|" + "---|" * len(keys),
    ]
    for r in results:
        dc = r.get("decoder covariance") or {}
        dcs = "-" if not dc.get("n") else f"{dc['mean_chi2_per_dof']:.2f} / {100 * dc['share_above_999']:.1f} %"
        cells = []
        for k in keys:
            s = r.get(k)
            cells.append(
                "-"
                if not s or not s["n_frames"]
                else f"{100 * s['flagged_at_1e-3']:.1f} % / {100 * s['p_below_0.05']:.0f} % / {s['ks_uniform_p']:.2g}"
            )
        lines.append(f"| {r['scenario']} | {r['centre_error_rms_px']:.3f} | {dcs} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


if __name__ == "__main__":
    if sys.argv[1:] == ["--table"]:  # the table of the stored results
        print(table(json.loads(OUT.read_text())["results"]))
    else:
        main()

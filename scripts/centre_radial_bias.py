"""Radial bias and covariance coverage of the decoder's LED centres against the simulator's truth.

For every decoded LED matched to a visible, uncut LED of ``truth_leds.csv``: the error
e = decoded - true centre of the imaged rim ellipse (``ellipse_u_px, ellipse_v_px``; the closed
form of the projected 3-D circle, ``tests/test_centre_radial_bias.py``). Reported per scenario:
the mean radial error (e . r_hat, r_hat: unit vector from the principal point; negative = towards
it), its split into the along-line (x) and along-readout (y) parts, the mean radial error in bins
of the distance from the principal point, the decoder's median sigma (sqrt(tr S / 2)), and the
covariance check: mean of e^T S^-1 e / 2 (1 when S is right) and the share above the 99.9 % point
of chi-square(2).

With lens distortion the rim's image is not a conic, and "its centre" depends on how it is
sampled: for those scenarios the errors are also given against the conic fitted
(``cv2.fitEllipseDirect``) to the exact distorted rim (4000 projected points) sampled the way the
decoder samples it, at its crossings of every read-out line (``vs_line_sampled``).

Each recording is decoded twice in the same run, with and without the decoder's local-level
correction of the centre (``occjax.decode.covariance.LOCAL_LEVEL_CORRECTION``), so before/after
numbers are same-run. Recordings are simulated into ``--cache`` when missing (seed 1).

Usage: OMP_NUM_THREADS=1 python scripts/centre_radial_bias.py [--cache /tmp/cb]
[--scenarios paper-table3:30,calibration:60,...] [--out docs/results/centre_radial_bias.json]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from occjax.decode import covariance, decode_recording  # noqa: E402
from occjax.io import read_recording  # noqa: E402

MATCH_PX = 3.0
CHI2_999 = 13.816  # chi-square(2) 99.9 % point
CHI2_95 = 5.991
BINS = (0, 100, 200, 300, 500, 1e9)
DEFAULT = "paper-table3:30,calibration:60,phone-1080p:30,paper-walk:30,tone:30,phone-photo-2fsook:4,phone-photo-tone:4"


def ensure(scenario: str, frames: int, cache: Path) -> Path:
    out = cache / scenario
    if not (out / "truth_leds.csv").exists():
        cmd = [sys.executable, "-m", "occjax", "simulate", "--scenario", scenario, "--frames", str(frames)]
        cmd += ["--seed", "1", "--out", str(out), "--overwrite"]
        subprocess.run(cmd, check=True, cwd=ROOT, capture_output=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    return out


def matched_truth(res, truth, max_px: float = MATCH_PX):
    """Yield (decoded LED dict, its true rim-ellipse centre (2,) px) for every decoded LED of
    ``res.frames`` that is the mutual nearest neighbour, within ``max_px``, of a visible, uncut,
    non-reflection LED of the ``truth_leds.csv`` table ``truth``."""
    for fr in res.frames:
        t = truth[(truth["frame"] == fr["index"]) & (truth["visible"] == 1) & (truth["cut_by_border"] == 0)]
        if "kind" in t.dtype.names:
            t = t[t["kind"] != "reflection"]
        xy = np.stack([t["ellipse_u_px"], t["ellipse_v_px"]], 1).astype(float)
        leds = fr["leds"]
        if not len(leds) or not len(xy):
            continue
        C = np.array([o["center_px"] for o in leds], float)
        D = np.hypot(*(C[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
        for j, o in enumerate(leds):
            i = int(np.argmin(D[j]))
            if D[j, i] < max_px and np.argmin(D[:, i]) == j:
                yield o, xy[i]


def errors(rec, res, truth) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Matched (n, 2) errors, (n, 2) true centres, (n, 2, 2) covariances."""
    E, T, S = [], [], []
    for o, xy in matched_truth(res, truth):
        E.append(np.asarray(o["center_px"], float) - xy)
        T.append(xy)
        S.append(o["center_cov_px2"])
    return np.array(E).reshape(-1, 2), np.array(T).reshape(-1, 2), np.array(S, float).reshape(-1, 2, 2)


def line_sampled_centres(name: str, frames: int, res) -> dict:
    """{(frame, rounded decoded centre): centre of the conic through the exact distorted rim's
    crossings of every read-out line} for the decoded LEDs (simulator geometry, seed 1)."""
    import cv2

    from occjax.sim.optics import led_geometry, project_points
    from occjax.sim.render import led_pose
    from occjax.sim.simulation import Simulation

    sim = Simulation(name, n_frames=frames, seed=1)
    cam = sim.camera
    ax = 0 if cam.readout_axis == "cols" else 1  # a read-out line is constant in this image axis
    out = {}
    for fr in res.frames:
        i = fr["index"]
        for led in sim.scene.leds:
            if led.kind == "reflection" or led.kind == "illumination":
                continue
            p, _ = led_pose(led, cam, sim.pose_arg(i), sim.t_frame(i))
            g = led_geometry(led, cam, p)
            if not g.renderable:
                continue
            rim, _ = project_points(led.rim(4000), cam, p)
            pts = []
            for x in np.arange(np.ceil(rim[:, ax].min()), np.floor(rim[:, ax].max()) + 1):
                a = rim[:, ax] - x
                idx = np.nonzero(np.sign(a) != np.sign(np.roll(a, -1)))[0]
                for k in idx:
                    k2 = (k + 1) % len(rim)
                    pts.append(rim[k] + a[k] / (a[k] - a[k2]) * (rim[k2] - rim[k]))
            if len(pts) < 6:
                continue
            (ex, ey), _, _ = cv2.fitEllipseDirect(np.array(pts, np.float32))
            for o in fr["leds"]:
                if math.hypot(o["center_px"][0] - g.ellipse[0], o["center_px"][1] - g.ellipse[1]) < MATCH_PX:
                    out[(i, *np.round(o["center_px"], 3))] = (ex, ey)
    return out


def summary(E, T, S, pp) -> dict:
    d = T - pp
    r = np.hypot(d[:, 0], d[:, 1])
    rh = d / np.maximum(r, 1e-9)[:, None]
    rad = (E * rh).sum(1)
    good = np.isfinite(S).all((1, 2))
    d2 = np.einsum("ki,kij,kj->k", E[good], np.linalg.inv(S[good]), E[good])
    sig = np.sqrt(np.trace(S[good], axis1=1, axis2=2) / 2)
    bins = []
    for lo, hi in zip(BINS[:-1], BINS[1:], strict=True):
        m = (r >= lo) & (r < hi)
        if m.sum() >= 5:
            bins.append({"r_px": [lo, hi if hi < 1e8 else None], "n": int(m.sum()), "radial_px": float(rad[m].mean())})
    return {
        "n": len(E),
        "radial_mean_px": float(rad.mean()),
        "radial_sd_px": float(rad.std()),
        "radial_x_part_px": float((E[:, 0] * rh[:, 0]).mean()),
        "radial_y_part_px": float((E[:, 1] * rh[:, 1]).mean()),
        "rms_px": float(np.sqrt((E**2).sum(1).mean())),
        "median_sigma_px": float(np.median(sig)),
        "bias_over_sigma": float(abs(rad.mean()) / np.median(sig)),
        "chi2_per_dof": float(d2.mean() / 2),
        "share_above_999": float(np.mean(d2 > CHI2_999)),
        "coverage_95": float(np.mean(d2 <= CHI2_95)),
        "bins": bins,
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cache", default="/tmp/centre_radial_bias")
    ap.add_argument("--scenarios", default=DEFAULT)
    ap.add_argument("--out", default=str(ROOT / "docs/results/centre_radial_bias.json"))
    args = ap.parse_args(argv)
    cache = Path(args.cache)
    cache.mkdir(parents=True, exist_ok=True)
    out = {}
    for item in args.scenarios.split(","):
        name, frames = item.split(":")
        path = ensure(name, int(frames), cache)
        rec = read_recording(path)
        cam = json.loads((path / "meta.json").read_text())["camera"]
        pp = np.array([cam["cx"], cam["cy"]])
        truth = np.genfromtxt(path / "truth_leds.csv", delimiter=",", names=True, dtype=None, encoding="utf-8")
        out[name] = {}
        for label, flag in (("before", False), ("after", True)):
            covariance.LOCAL_LEVEL_CORRECTION = flag
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                res = decode_recording(rec)
            s = summary(*errors(rec, res, truth), pp)
            if any(float(cam.get(k, 0.0) or 0.0) for k in ("k1", "k2", "p1", "p2", "k3")):
                ls = line_sampled_centres(name, int(frames), res)
                E2, S2 = [], []
                for fr in res.frames:
                    for o in fr["leds"]:
                        c = ls.get((fr["index"], *np.round(o["center_px"], 3)))
                        if c is not None:
                            E2.append(np.subtract(o["center_px"], c))
                            S2.append(o["center_cov_px2"])
                E2, S2 = np.array(E2).reshape(-1, 2), np.array(S2, float).reshape(-1, 2, 2)
                d2 = np.einsum("ki,kij,kj->k", E2, np.linalg.inv(S2), E2)
                s["vs_line_sampled"] = {
                    "n": len(E2), "rms_px": float(np.sqrt((E2**2).sum(1).mean())), "chi2_per_dof": float(d2.mean() / 2),
                    "share_above_999": float(np.mean(d2 > CHI2_999)),
                }  # fmt: skip
                print(f"   vs line-sampled conic of the distorted rim: {s['vs_line_sampled']}")
            out[name][label] = s
            bins = " ".join(f"{b['r_px'][0]}+:{b['radial_px']:+.3f}" for b in s["bins"])
            print(
                f"{name:20s} {label:6s} n={s['n']:4d} radial {s['radial_mean_px']:+.4f} (x {s['radial_x_part_px']:+.4f}"
                f" y {s['radial_y_part_px']:+.4f}) sd {s['radial_sd_px']:.3f} rms {s['rms_px']:.3f}"
                f" sigma {s['median_sigma_px']:.3f} |b|/sig {s['bias_over_sigma']:.2f} chi2/dof {s['chi2_per_dof']:.2f}"
                f" >99.9% {100 * s['share_above_999']:.1f}% cov95 {s['coverage_95']:.3f} | {bins}",
                flush=True,
            )
    covariance.LOCAL_LEVEL_CORRECTION = True
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()

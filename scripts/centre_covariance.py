"""Validation of the decoder's per-LED centre covariance (``center_cov_px2``) against truth.

For every decoded LED matched to a true LED: the centre error e = decoded - true (px) and the
reported 2x2 covariance S. If S is honest, d^2 = e^T S^-1 e is chi-square with 2 degrees of
freedom: 5 % of LEDs above 5.99 (coverage 0.95), median d^2 = 1.39, and |e| / sqrt(trace S / 2)
has median 1.18 for an isotropic S. Reported per case: coverage, median |e| / sqrt(trace S / 2),
per-axis coverage of the 95 % interval, the median sigma (px) and the median |e| (px).

Material (none of it was used to design the covariance, see docs/decoder.md "Centre covariance"):

* ``robustness``: the cases of ``scripts/decode_robustness.py`` (the independent renderer
  ``tests/_stripes.py`` wrapped with emission profiles, vignetting, tone curves, colour JPEG 4:2:0,
  blur, motion, resolutions and read-out times), ``--renders`` renders each;
* ``sim``: the simulator's scenarios (``occjax simulate``), centres against ``truth_leds.csv``
  (the projection of the LED centre, u_px, v_px).

Usage: OMP_NUM_THREADS=1 python scripts/centre_covariance.py [--renders 8] [--only SUBSTR]
[--sim-frames 30] [--no-sim] [--no-robustness] [--out benchmarks/results/centre_covariance.json]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))
sys.path.insert(0, str(ROOT / "tests"))

import decode_robustness as rb  # noqa: E402

from occjax.decode import decode_frame, decode_recording  # noqa: E402
from occjax.io import read_recording  # noqa: E402

cv2.setNumThreads(1)
CHI2_95 = 5.991  # chi-square(2) 95 % quantile
MATCH_PX = 3.0
FIXED_SIGMA_PX = 0.3  # occjax.locate's DEFAULT_PIXEL_SIGMA before the per-LED covariance


def summary(E, S) -> dict:
    """Coverage statistics of errors E (n, 2) under covariances S (n, 2, 2)."""
    E, S = np.asarray(E, float).reshape(-1, 2), np.asarray(S, float).reshape(-1, 2, 2)
    good = np.isfinite(S).all((1, 2)) & np.isfinite(E).all(1)
    n_bad = int((~good).sum())
    E, S = E[good], S[good]
    if not len(E):
        return {"n": 0, "n_without_cov": n_bad}
    d2 = np.einsum("ki,kij,kj->k", E, np.linalg.inv(S), E)
    ratio = np.hypot(E[:, 0], E[:, 1]) / np.sqrt(np.trace(S, axis1=1, axis2=2) / 2)
    zx, zy = E[:, 0] / np.sqrt(S[:, 0, 0]), E[:, 1] / np.sqrt(S[:, 1, 1])
    n = len(E)
    cov = float(np.mean(d2 <= CHI2_95))
    return {
        "n": n,
        "n_without_cov": n_bad,
        "coverage": cov,
        "coverage_2se": 2 * math.sqrt(0.95 * 0.05 / n),
        "median_ratio": float(np.median(ratio)),
        "median_d2": float(np.median(d2)),
        "coverage_x": float(np.mean(np.abs(zx) <= 1.96)),
        "coverage_y": float(np.mean(np.abs(zy) <= 1.96)),
        "median_sigma_px": float(np.median(np.sqrt(np.trace(S, axis1=1, axis2=2) / 2))),
        "median_err_px": float(np.median(np.hypot(E[:, 0], E[:, 1]))),
        "p95_err_px": float(np.percentile(np.hypot(E[:, 0], E[:, 1]), 95)),
        # the solvers' previous noise model: one sigma for every LED (occjax.locate, 0.3 px)
        "fixed_sigma_px": FIXED_SIGMA_PX,
        "coverage_fixed": float(np.mean((E**2).sum(1) <= CHI2_95 * FIXED_SIGMA_PX**2)),
        "median_ratio_fixed": float(np.median(np.hypot(E[:, 0], E[:, 1]) / FIXED_SIGMA_PX)),
    }


def _match(leds, truth_xy):
    """Greedy nearest pairs within MATCH_PX: [(led dict, true (x, y))]."""
    pairs = sorted(
        (math.hypot(o["center_px"][0] - t[0], o["center_px"][1] - t[1]), i, j)
        for i, t in enumerate(truth_xy)
        for j, o in enumerate(leds)
    )
    used_i, used_j, out = set(), set(), []
    for d, i, j in pairs:
        if d < MATCH_PX and i not in used_i and j not in used_j:
            used_i.add(i)
            used_j.add(j)
            out.append((leds[j], truth_xy[i]))
    return out


def robustness_case(params: dict, seeds) -> tuple[list, list]:
    E, S = [], []
    for seed in seeds:
        img, truth, kw, _ = rb.scene(params, seed)
        tr = kw.pop("row_time_s")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            leds = decode_frame(img, tr, **kw)
        for o, t in _match(leds, [t["center"] for t in truth["leds"]]):
            E.append(np.subtract(o["center_px"], t))
            S.append(o["center_cov_px2"])
    return E, S


def sim_case(scenario: str, frames: int, seed: int, workdir: Path) -> tuple[list, list, list]:
    """Errors against the centre of the imaged rim ellipse (``ellipse_u_px``, what the outline
    fit measures), the same against the projected LED centre (``u_px``: differs by the
    perspective and distortion offset of the disc), and the covariances."""
    out = workdir / f"{scenario}-{seed}"
    cmd = [sys.executable, "-m", "occjax", "simulate", "--scenario", scenario, "--frames", str(frames)]
    cmd += ["--seed", str(seed), "--out", str(out), "--overwrite"]
    subprocess.run(cmd, check=True, cwd=ROOT, capture_output=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    rec = read_recording(out)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = decode_recording(rec)
    truth = np.genfromtxt(out / "truth_leds.csv", delimiter=",", names=True, dtype=None, encoding="utf-8")
    E, Ep, S = [], [], []
    for fr in res.frames:
        t = truth[(truth["frame"] == fr["index"]) & (truth["visible"] == 1) & (truth["cut_by_border"] == 0)]
        if "kind" in t.dtype.names:
            t = t[t["kind"] != "reflection"]
        ell = [(float(a), float(b)) for a, b in zip(t["ellipse_u_px"], t["ellipse_v_px"], strict=True)]
        proj = {e: (float(a), float(b)) for e, a, b in zip(ell, t["u_px"], t["v_px"], strict=True)}
        for o, xy in _match(fr["leds"], ell):
            E.append(np.subtract(o["center_px"], xy))
            Ep.append(np.subtract(o["center_px"], proj[xy]))
            S.append(o["center_cov_px2"])
    return E, Ep, S


SIM_CASES = [  # (scenario, seed, frames: None = --sim-frames)
    ("paper-table3", 1, None),
    ("paper-grid", 1, None),
    ("distance-sweep", 1, 64),
    ("paper-walk", 1, None),
    ("calibration", 1, 60),
    ("phone-1080p", 1, None),
    ("tone", 1, None),
    ("camera-4000x3000-jpeg", 1, 10),
    ("phone-photo-2fsook", 1, 4),
    ("phone-photo-tone", 1, 4),
]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--renders", type=int, default=8)
    ap.add_argument("--only", default=None)
    ap.add_argument("--sim-frames", type=int, default=30)
    ap.add_argument("--no-sim", action="store_true")
    ap.add_argument("--no-robustness", action="store_true")
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/centre_covariance.json"))
    args = ap.parse_args(argv)
    results = []
    t0 = time.time()

    def show(group, name, s):
        if not s.get("n"):
            print(f"{group:12s} {name:58s} n=0")
            return
        print(
            f"{group:12s} {name[:58]:58s} n={s['n']:4d} cov={s['coverage']:.3f} med_ratio={s['median_ratio']:.2f}"
            f" x={s['coverage_x']:.2f} y={s['coverage_y']:.2f} sigma={s['median_sigma_px']:.3f}"
            f" |e|={s['median_err_px']:.3f} p95={s['p95_err_px']:.3f}"
            f" | fixed 0.3 px: cov={s['coverage_fixed']:.3f} ratio={s['median_ratio_fixed']:.2f}",
            flush=True,
        )

    allE, allS = [], []
    if not args.no_robustness:
        for ci, (group, name, kw) in enumerate(rb._cases()):
            if args.only and args.only not in name:
                continue
            p = dict(rb.BASE, **kw)
            n = min(args.renders, p["renders"] or args.renders)
            seeds = [(ci + 1) * 1000 + 500 + i for i in range(n)]  # not the robustness sweep's seeds
            E, S = robustness_case(p, seeds)
            s = summary(E, S)
            show(group, name, s)
            results.append({"source": "robustness", "group": group, "case": name, **s})
            allE += E
            allS += S
    if not args.no_sim:
        with tempfile.TemporaryDirectory() as td:
            for scen, seed, frames in SIM_CASES:
                if args.only and args.only not in scen:
                    continue
                E, Ep, S = sim_case(scen, frames or args.sim_frames, seed, Path(td))
                s = summary(E, S)
                sp = summary(Ep, S)
                show("sim", scen, s)
                show("sim (proj.)", scen, sp)
                results.append({"source": "sim", "group": "sim", "case": scen, **s, "vs_projected_centre": sp})
                allE += E
                allS += S
    s = summary(allE, allS)
    show("all", "all LEDs", s)
    out = {"all": s, "cases": results, "seconds": time.time() - t0}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()

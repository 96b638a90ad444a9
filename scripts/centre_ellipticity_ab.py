"""Same-run A/B of the decoder's ellipticity correction (``occjax.decode.covariance``
``ELLIPTICITY_CORRECTION``: the outline's fitted 2nd harmonic moves a circle fit's centre by b_h,
subtracted from the centre, its noise in the covariance; before: b_h b_h^T in the covariance).

On the same frames, decoded with the switch off and on: rms centre error (px) against truth and
the coverage statistics of d^2 = e^T S^-1 e (chi2/dof = mean d^2 / 2 with its standard error,
share inside the chi-square(2) 95 % point, per-axis coverage). Material: the robustness cases of
``scripts/decode_robustness.py`` (the independent renderer ``occjax/testing/stripes.py``, seeds of
``scripts/centre_covariance.py``) and simulator recordings with ``truth_leds.csv`` (rim-ellipse
centres; ``scripts/recording_model_data.py`` directories).

Usage: OMP_NUM_THREADS=1 python scripts/centre_ellipticity_ab.py [--renders 2] [--only SUBSTR]
[--no-robustness] [DIR ...] [--out docs/results/centre_ellipticity_ab.json]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

import centre_covariance as cc  # noqa: E402
import decode_robustness as rb  # noqa: E402
from centre_radial_bias import MATCH_PX, matched_truth  # noqa: E402

from occjax.decode import covariance, decode_recording  # noqa: E402
from occjax.io import read_recording  # noqa: E402

CHI2_95 = 5.991


def stats(E, S) -> dict:
    E, S = np.asarray(E, float).reshape(-1, 2), np.asarray(S, float).reshape(-1, 2, 2)
    good = np.isfinite(S).all((1, 2)) & np.isfinite(E).all(1)
    E, S = E[good], S[good]
    if len(E) < 2:
        return {"n": int(len(E))}
    d2 = np.einsum("ki,kij,kj->k", E, np.linalg.inv(S), E)
    return {
        "n": int(len(E)),
        "rms_px": float(np.sqrt(np.mean(np.sum(E * E, 1)))),
        "chi2_per_dof": float(d2.mean() / 2),
        "chi2_per_dof_se": float(d2.std(ddof=1) / 2 / np.sqrt(len(E))),
        "coverage": float(np.mean(d2 <= CHI2_95)),
        "coverage_x": float(np.mean(np.abs(E[:, 0]) <= 1.96 * np.sqrt(S[:, 0, 0]))),
        "coverage_y": float(np.mean(np.abs(E[:, 1]) <= 1.96 * np.sqrt(S[:, 1, 1]))),
    }


def with_flag(flag: bool, fn):
    saved = covariance.ELLIPTICITY_CORRECTION
    covariance.ELLIPTICITY_CORRECTION = flag
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return fn()
    finally:
        covariance.ELLIPTICITY_CORRECTION = saved


def robustness(renders: int, only=None):
    for ci, (group, name, kw) in enumerate(rb._cases()):
        if only and only not in name:
            continue
        prm = dict(rb.BASE, **kw)
        n = min(renders, prm["renders"] or renders)
        seeds = [(ci + 1) * 1000 + 500 + i for i in range(n)]
        run = lambda prm=prm, seeds=seeds: cc.robustness_case(prm, seeds)  # noqa: E731
        yield f"{group}: {name}", {f: with_flag(f, run) for f in (False, True)}


def recording(path: Path):
    rec = read_recording(path)
    truth = np.genfromtxt(path / "truth_leds.csv", delimiter=",", names=True, dtype=None, encoding="utf-8")

    def run():
        E, S = [], []
        for o, xy in matched_truth(decode_recording(rec), truth, MATCH_PX):
            E.append(np.asarray(o["center_px"], float) - xy)
            S.append(o["center_cov_px2"])
        return E, S

    return {f: with_flag(f, run) for f in (False, True)}


def line(name, r):
    a, b = r["before"], r["after"]
    if a.get("n", 0) < 2 or b.get("n", 0) < 2:
        return f"{name[:60]:60s} n={a.get('n')}"
    return (
        f"{name[:60]:60s} n={b['n']:4d} rms {a['rms_px']:.4f} -> {b['rms_px']:.4f} px | chi2/dof "
        f"{a['chi2_per_dof']:.2f} -> {b['chi2_per_dof']:.2f} +- {b['chi2_per_dof_se']:.2f} | cov {a['coverage']:.3f} -> "
        f"{b['coverage']:.3f} | x/y {a['coverage_x']:.2f}/{a['coverage_y']:.2f} -> {b['coverage_x']:.2f}/{b['coverage_y']:.2f}"
    )


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("dirs", nargs="*")
    ap.add_argument("--renders", type=int, default=2)
    ap.add_argument("--only", default=None)
    ap.add_argument("--no-robustness", action="store_true")
    ap.add_argument("--out", default=str(ROOT / "docs/results/centre_ellipticity_ab.json"))
    a = ap.parse_args(argv)
    out, allE = {}, {False: ([], []), True: ([], [])}
    for d in a.dirs:
        r = recording(Path(d))
        out[Path(d).name] = {"before": stats(*r[False]), "after": stats(*r[True])}
        print(line(Path(d).name, out[Path(d).name]), flush=True)
    if not a.no_robustness:
        for name, r in robustness(a.renders, a.only):
            out[name] = {"before": stats(*r[False]), "after": stats(*r[True])}
            for f in (False, True):
                allE[f][0].extend(r[f][0])
                allE[f][1].extend(r[f][1])
            print(line(name, out[name]), flush=True)
        out["robustness (all cases)"] = {"before": stats(*allE[False]), "after": stats(*allE[True])}
        print(line("robustness (all cases)", out["robustness (all cases)"]), flush=True)
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()

"""Which part of the decoder's centre covariance covers what: chi2/dof of the centre errors per
part and per LED size / edge width, on simulated recordings with truth.

For every decoded LED matched to a visible, uncut LED of ``truth_leds.csv`` (the centre of the
imaged rim ellipse, ``ellipse_u_px, ellipse_v_px``; for distorted lenses the line-sampled conic
of ``centre_radial_bias.line_sampled_centres`` is not used here): the error e and the parts of
:func:`occjax.decode.covariance.centre_covariance` (``parts=True``: Sn noise sandwich, Sb band /
local-level, F pixel-scale floor), captured by wrapping the function during the decode (matched
to the output by trace, which the image-axis transposition keeps). Reported: chi2/dof =
mean e^T S^-1 e / 2 (1 when S is right), the share beyond the 95 % and 99.9 % points of
chi-square(2), per-axis 95 % coverage, for S and for its parts alone / in pairs, and chi2/dof of S
in bins of LED radius and edge width sigma_e.

Usage: OMP_NUM_THREADS=1 python scripts/centre_covariance_parts.py DIR [DIR ...]
[--robustness RENDERS] [--only CASE] [--out docs/results/centre_covariance_parts.json]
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

from centre_radial_bias import MATCH_PX, matched_truth  # noqa: E402

from occjax.decode import covariance, decode_recording  # noqa: E402
from occjax.io import read_recording  # noqa: E402

CHI2_95, CHI2_999 = 5.991, 13.816
# the covariance with the module's switches set otherwise (same centres: they do not move them)
VARIANT_FLAGS = ("ELLIPTICITY_TERM", "LOCAL_COHERENCE", "READOUT_FLOOR")
VARIANTS = {
    "before": (False, False, False), "+ local coherence": (True, True, True),
    "+ local coherence, no readout floor": (True, True, False),
}  # fmt: skip


def capture(rec, frames=None, decode=None):
    """Decode with the covariance parts recorded: (result, {trace key: dict of parts})."""
    orig = covariance.centre_covariance
    store = {}

    def wrapped(*a, **kw):
        S, shift, parts = orig(*a, **kw, parts=True)
        alt = {}
        saved = {k: getattr(covariance, k) for k in VARIANT_FLAGS}
        try:
            for name, flags in VARIANTS.items():
                for k, f in zip(VARIANT_FLAGS, flags, strict=True):
                    setattr(covariance, k, f)
                alt[name] = orig(*a, **kw)[0]
        finally:
            for k, f in saved.items():
                setattr(covariance, k, f)
        K = S.shape[0]
        for k in range(K):
            if np.isfinite(S[k]).all():
                store[float(np.float64(S[k, 0, 0] + S[k, 1, 1]))] = {
                    **{f"S[{n}]": v[k] for n, v in alt.items()},
                    "S": S[k], "Sn": parts["Sn"][k], "Sb": parts["Sb"][k], "F": parts["F"][k],
                    "sig_e": float(parts["sig_e"][k]), "kappa": float(parts["kappa"][k]),
                    "n_pts": int(parts["keep"][k].sum()),
                }  # fmt: skip
        return S, shift

    covariance.centre_covariance = wrapped
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = decode(rec) if decode else decode_recording(rec)
    finally:
        covariance.centre_covariance = orig
    return res, store


def collect(path: Path) -> list[dict]:
    rec = read_recording(path)
    meta = json.loads((path / "meta.json").read_text())
    cols = meta.get("readout_axis", "rows") == "cols"
    res, store = capture(rec)
    truth = np.genfromtxt(path / "truth_leds.csv", delimiter=",", names=True, dtype=None, encoding="utf-8")
    out = []
    for o, xy in matched_truth(res, truth, MATCH_PX):
        S = np.array(o["center_cov_px2"], float)
        p = store.get(float(S[0, 0] + S[1, 1]))
        if p is None or not np.isfinite(S).all():
            continue
        e = np.asarray(o["center_px"], float) - xy
        if cols:  # parts are in the oriented crop frame: x along lines
            e = e[::-1]
        out.append({"e": e, "radius": float(o["radius_px"]), **p})
    return out


def robustness_rows(renders: int, only=None) -> dict:
    """{case: rows} on the renders of scripts/decode_robustness.py (the independent renderer
    occjax/testing/stripes.py), seeds as in scripts/centre_covariance.py."""
    sys.path.insert(0, str(ROOT / "scripts"))
    import centre_covariance as cc
    import decode_robustness as rb

    from occjax.decode import decode_frame

    out = {}
    for ci, (_group, name, kw) in enumerate(rb._cases()):
        if only and only not in name:
            continue
        prm = dict(rb.BASE, **kw)
        n = min(renders, prm["renders"] or renders)
        rows = []
        for seed in [(ci + 1) * 1000 + 500 + i for i in range(n)]:
            img, truth, dkw, _ = rb.scene(prm, seed)
            tr = dkw.pop("row_time_s")
            cols = dkw.get("readout_axis", "rows") == "cols"
            leds, store = capture(None, decode=lambda _r, img=img, tr=tr, dkw=dkw: decode_frame(img, tr, **dkw))
            for o, t in cc._match(leds, [t["center"] for t in truth["leds"]]):
                S = np.array(o["center_cov_px2"], float)
                p = store.get(float(S[0, 0] + S[1, 1]))
                if p is None:
                    continue
                e = np.subtract(o["center_px"], t)
                rows.append({"e": e[::-1] if cols else e, "radius": float(o["radius_px"]), **p})
        out[name] = rows
        if rows:
            E = np.array([r["e"] for r in rows])
            line = " ".join(
                f"{k}: {stats(E, np.array([r[k] for r in rows]))['chi2_per_dof']:.2f}/"
                f"{1 - stats(E, np.array([r[k] for r in rows]))['beyond_95']:.2f}"
                for k in rows[0]
                if k.startswith("S") and k not in ("Sn", "Sb")
            )
            print(f"  {name[:50]:50s} n={len(rows):3d} chi2/dof / coverage  {line}", flush=True)
    return out


def stats(E, S) -> dict:
    d2 = np.einsum("ki,kij,kj->k", E, np.linalg.inv(S), E)
    return {
        "n": len(E),
        "chi2_per_dof": float(d2.mean() / 2),
        "median_d2": float(np.median(d2)),
        "beyond_95": float(np.mean(d2 > CHI2_95)),
        "beyond_999": float(np.mean(d2 > CHI2_999)),
        "cov_x": float(np.mean(np.abs(E[:, 0]) <= 1.96 * np.sqrt(S[:, 0, 0]))),
        "cov_y": float(np.mean(np.abs(E[:, 1]) <= 1.96 * np.sqrt(S[:, 1, 1]))),
        "chi2_x": float(np.mean(E[:, 0] ** 2 / S[:, 0, 0])),
        "chi2_y": float(np.mean(E[:, 1] ** 2 / S[:, 1, 1])),
    }


def report(name: str, rows: list[dict]) -> dict:
    E = np.array([r["e"] for r in rows])
    get = {k: np.array([r[k] for r in rows]) for k in ("S", "Sn", "Sb", "F")}
    alts = {k: np.array([r[k] for r in rows]) for k in rows[0] if k.startswith("S[")}
    eye = 1e-12 * np.eye(2)
    out = {"n": len(rows), "rms_px": float(np.sqrt((E**2).sum(1).mean()))}
    for label, S in (
        ("S", get["S"]), ("Sn", get["Sn"] + eye), ("Sn+Sb", get["Sn"] + get["Sb"] + eye), ("Sn+F", get["Sn"] + get["F"]),
        *alts.items(),
    ):  # fmt: skip
        out[label] = stats(E, S)
    tr = {k: float(np.median(np.trace(v, axis1=1, axis2=2) / 2)) for k, v in get.items()}
    out["median_var_px2"] = tr
    r = np.array([x["radius"] for x in rows])
    se = np.array([x["sig_e"] for x in rows])
    out["by_radius"] = []
    for lo, hi in ((0, 12), (12, 20), (20, 35), (35, 70), (70, 1e9)):
        m = (r >= lo) & (r < hi)
        if m.sum() >= 8:
            out["by_radius"].append({"r": [lo, hi], "n": int(m.sum()), **stats(E[m], get["S"][m])})
    out["by_sig_e"] = []
    for lo, hi in ((0, 0.8), (0.8, 1.2), (1.2, 1.8), (1.8, 1e9)):
        m = (se >= lo) & (se < hi)
        if m.sum() >= 8:
            out["by_sig_e"].append({"sig_e": [lo, hi], "n": int(m.sum()), **stats(E[m], get["S"][m])})
    print(f"== {name}: n={len(rows)} rms {out['rms_px']:.3f} px, median var parts {tr}")
    for k in ("S", "Sn", "Sn+Sb", "Sn+F", *alts):
        s = out[k]
        print(
            f"  {k:18s} chi2/dof {s['chi2_per_dof']:.2f} (x {s['chi2_x']:.2f} y {s['chi2_y']:.2f}) >95% {s['beyond_95']:.3f}"
            f" >99.9% {s['beyond_999']:.3f} cov x {s['cov_x']:.2f} y {s['cov_y']:.2f}"
        )
    for b in out["by_radius"]:
        print(
            f"  r {b['r']}: n={b['n']} chi2/dof {b['chi2_per_dof']:.2f} (x {b['chi2_x']:.2f} y {b['chi2_y']:.2f}) >95% {b['beyond_95']:.3f}"
        )
    for b in out["by_sig_e"]:
        print(
            f"  sig_e {b['sig_e']}: n={b['n']} chi2/dof {b['chi2_per_dof']:.2f} (x {b['chi2_x']:.2f} y {b['chi2_y']:.2f}) >95% {b['beyond_95']:.3f}"
        )
    sys.stdout.flush()
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("dirs", nargs="*")
    ap.add_argument("--robustness", type=int, default=0, help="renders per robustness case (0: none)")
    ap.add_argument("--only", default=None)
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    res = {}
    for d in args.dirs:
        res[Path(d).name] = report(Path(d).name, collect(Path(d)))
    if args.robustness:
        cases = robustness_rows(args.robustness, args.only)
        allrows = [r for rows in cases.values() for r in rows]
        res["robustness (all cases)"] = report("robustness (all cases)", allrows)
        res["robustness cases"] = {}
        for name, rows in cases.items():
            if len(rows) >= 4:
                E = np.array([r["e"] for r in rows])
                res["robustness cases"][name] = {
                    k: stats(E, np.array([r[k] for r in rows])) for k in rows[0] if k.startswith("S")
                    and k not in ("Sn", "Sb")
                }  # fmt: skip
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()

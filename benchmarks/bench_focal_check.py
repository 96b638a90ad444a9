"""Speed of the focal check's dC/df (occjax.focal_check.focal_dependence): derivatives at each fix
(occjax.geometry.focal_sensitivity, now) against re-solving every fix at F (1 +- 1e-3) and once
with the focal free (focal_check.finite_difference, before), same process, alternating.

``locate_recording`` on datasets/default without camera.fx at ``--focal-px 650`` (every frame
goes through the focal check), recording model, per frame and paper method. Times: the focal
check's call alone and the whole locate call; round 0 includes each variant's compilation.

    python benchmarks/bench_focal_check.py [--rounds 3]   # -> benchmarks/results/bench_focal_check.json
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))
OUT = ROOT / "benchmarks" / "results" / "bench_focal_check.json"


def main():
    from bench_common import current_revision

    from occjax import focal_check
    from occjax.decode import decode_recording
    from occjax.io import read_recording
    from occjax.locate import locate_recording, resolve_intrinsics, solve_frames

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    rec = read_recording(ROOT / "datasets" / "default")
    rec.camera = {k: v for k, v in rec.camera.items() if k not in ("fx", "fy")}
    dec = decode_recording(rec)
    implicit = focal_check.focal_dependence
    spent = []

    def resolved(sol, pts, world, mask, rp, sg, noise, F, lens=None, variant=None):
        intr = resolve_intrinsics(rec, F)
        method = "joint" if variant is None else "paper"

        def solve(P, W, M, RP, SG, s, focal):
            if focal is None:
                return solve_frames(P, W, M, dataclasses.replace(intr, focal_px=None), RP, SG, "joint", s)
            return solve_frames(P, W, M, dataclasses.replace(intr, focal_px=float(focal)), RP, SG, method, s, variant)

        return focal_check.finite_difference(solve, pts, world, mask, rp, sg, noise, F)

    def timed(fn):
        def call(*a, **kw):
            t0 = time.perf_counter()
            out = fn(*a, **kw)
            spent.append(time.perf_counter() - t0)
            return out

        return call

    paths = {
        "recording model": {},
        "per frame": {"per_frame": True},
        "paper (rectified)": {"method": "paper", "paper_variant": "rectified"},
    }
    rows = []
    for name, opts in paths.items():
        for rnd in range(args.rounds):
            for variant, fn in (("implicit", implicit), ("re-solve", resolved)):
                focal_check.focal_dependence = timed(fn)
                spent.clear()
                t0 = time.perf_counter()
                res = locate_recording(copy.deepcopy(rec), decoded=dec, focal_px=650.0, **opts)
                total = time.perf_counter() - t0
                sig = np.array([f["sigma_m"] for f in res.frames if f["sigma_m"] is not None])
                rows.append(
                    dict(
                        path=name,
                        round=rnd,
                        variant=variant,
                        focal_check_s=sum(spent),
                        locate_s=total,
                        statuses=sorted({f["status"] for f in res.frames}),
                        median_sigma_z_m=float(np.median(sig[:, 2])) if sig.size else None,
                    )
                )
                print(json.dumps(rows[-1]), flush=True)
    focal_check.focal_dependence = implicit
    summary = {}
    for name in paths:
        for variant in ("implicit", "re-solve"):
            warm = [r for r in rows if r["path"] == name and r["variant"] == variant and r["round"] > 0]
            first = next(r for r in rows if r["path"] == name and r["variant"] == variant and r["round"] == 0)
            summary[f"{name} / {variant}"] = dict(
                first_focal_check_s=first["focal_check_s"],
                warm_focal_check_s=float(np.median([r["focal_check_s"] for r in warm])) if warm else None,
                warm_locate_s=float(np.median([r["locate_s"] for r in warm])) if warm else None,
            )
    doc = {"revision": current_revision(), "frames": len(dec.frames), "rows": rows, "summary": summary}
    OUT.write_text(json.dumps(doc, indent=1) + "\n")
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()

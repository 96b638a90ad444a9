"""Decoder time per frame and per stage (one thread), this checkout batched against a previous commit.

    python benchmarks/bench_decode_stages.py [--baseline REF] [--rounds 3] [--batch 16]
                                             [--out benchmarks/results/decode_stages.json]

Programs, each in fresh processes alternating over ``--rounds`` (thread CPU time; the machine is
shared, so only the same run's ratios count): ``baseline`` (``git archive REF``: its
``decode_frame_p`` frame by frame), ``baseline_B`` (REF batched as ``current_B``, where REF has
``decode_frames_p``), ``current_1`` (this checkout, batches of one frame) and
``current_B`` (this checkout, ``decode_frames_p`` over ``--batch`` frames at a time, fewer
where they exceed ``occjax.decode.BATCH_PIXELS``, as ``decode_recording`` reads them). Recordings: ``datasets/default`` (paper-table3 framing, 2FSOOK,
600x800) and ``bench_decode_ab``'s simulated ``tone`` and ``phone-1080p``.

Stages (the decoder's own functions, timed by wrappers in the child; ms per frame): ``prepare``
(orientation), ``regions`` (``detect_regions``), ``masks`` (``region_masks``), ``measure`` (the
measurement stacks: ``measure_batch`` / ``measure_crops``, of which ``covariance`` is the centre
covariance), ``spectral`` (``_spectral``: core and whole-extent spectra), ``halo`` (the
whole-extent profiles), ``total`` (everything, per frame). Medians over rounds.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))

CHILD = r"""
import os, json, sys, time
for v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"): os.environ[v] = "1"
import cv2, numpy as np; cv2.setNumThreads(1)
from occjax.io import read_recording
import occjax.decode
from occjax.decode import covariance, frame, measure
B = int(sys.argv[1]); passes = int(sys.argv[2])
acc = {}
def wrap(mod, name, key):
    f = getattr(mod, name, None)
    if f is None:
        return
    def w(*a, **k):
        t = time.thread_time()
        try:
            return f(*a, **k)
        finally:
            acc[key] = acc.get(key, 0.0) + time.thread_time() - t
    setattr(mod, name, w)
wrap(frame, "prepare", "prepare"); wrap(frame, "detect_regions", "regions"); wrap(frame, "region_masks", "masks")
wrap(frame, "measure_batch", "measure"); wrap(frame, "measure_crops", "measure")
wrap(measure.covariance, "centre_covariance", "covariance")
wrap(frame, "_spectral", "spectral"); wrap(frame, "_halo_profiles", "halo")
res = {}
for r in sys.argv[3:]:
    rec = read_recording(r); mod = rec.modulation
    p = frame.FrameParams(row_time_s=rec.row_time_s, freqs_hz=tuple(mod.frequencies_hz), scheme=mod.name,
                          readout_axis=rec.readout_axis, exposure_s=rec.exposure_s,
                          **({"drift": mod.drift} if hasattr(mod, "drift") else {}))
    frames = [np.array(img) for _, img in rec.iter_frames()]
    batched = B > 0 and hasattr(frame, "decode_frames_p")
    px = int(np.prod(frames[0].shape[:2]))
    step = max(1, min(B, -(-occjax.decode.BATCH_PIXELS // px))) if batched else 1  # (as decode_recording)
    def run():
        if batched:
            for i in range(0, len(frames), step):
                frame.decode_frames_p(frames[i:i + step], p, True)
        else:
            for img in frames:
                frame.decode_frame_p(img, p, True)
    run()
    acc.clear()
    t = time.thread_time()
    for _ in range(passes):
        run()
    n = passes * len(frames)
    out = {k: 1e3 * v / n for k, v in acc.items()}
    out["total"] = 1e3 * (time.thread_time() - t) / n
    res[os.path.basename(r)] = out
print(json.dumps(res))
"""


def main():
    from bench_decode_ab import recordings

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", default="HEAD")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--passes", type=int, default=2)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "decode_stages.json"))
    args = ap.parse_args()
    recs = [str(r) for r in recordings()]
    rev = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "--short", args.baseline], capture_output=True, text=True
    )
    runs: dict = {}
    with tempfile.TemporaryDirectory(prefix="bench_decode_stages-") as tmp:
        base = Path(tmp) / "baseline"
        base.mkdir()
        arch = subprocess.run(
            ["git", "-C", str(ROOT), "archive", args.baseline, "occjax"], capture_output=True, check=True
        )
        subprocess.run(["tar", "-x", "-C", str(base)], input=arch.stdout, check=True)
        progs = {
            "baseline": (base, 0),
            f"baseline_{args.batch}": (base, args.batch),
            "current_1": (ROOT, 1),
            f"current_{args.batch}": (ROOT, args.batch),
        }
        for rnd in range(args.rounds):
            order = list(progs) if rnd % 2 == 0 else list(progs)[::-1]
            for name in order:
                tree, b = progs[name]
                env = {**os.environ, "PYTHONPATH": str(tree)}
                r = subprocess.run(
                    [sys.executable, "-c", CHILD, str(b), str(args.passes), *recs],
                    capture_output=True,
                    text=True,
                    check=True,
                    cwd=tree,
                    env=env,
                )
                runs.setdefault(name, []).append(json.loads(r.stdout.strip().splitlines()[-1]))
                print(rnd, name, {k: round(v["total"], 2) for k, v in runs[name][-1].items()}, flush=True)
    med = {
        n: {rec: {k: float(np.median([r[rec].get(k, 0.0) for r in v])) for k in v[0][rec]} for rec in v[0]}
        for n, v in runs.items()
    }
    result = {
        "baseline": rev.stdout.strip(),
        "batch": args.batch,
        "load_avg": os.getloadavg(),
        "ms_per_frame_median": med,
        "speedup_total_vs_baseline": {
            n: {rec: med["baseline"][rec]["total"] / med[n][rec]["total"] for rec in med[n]} for n in med
        },
        f"speedup_total_vs_baseline_{args.batch}": {
            n: {rec: med[f"baseline_{args.batch}"][rec]["total"] / med[n][rec]["total"] for rec in med[n]} for n in med
        },
        "runs": runs,
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps({k: v for k, v in result.items() if k != "runs"}, indent=1))


if __name__ == "__main__":
    main()

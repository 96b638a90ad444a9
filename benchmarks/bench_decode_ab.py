"""Decoder A/B against a previous commit: the same decisions, and the one-core time per frame.

    python benchmarks/bench_decode_ab.py [--baseline REF] [--rounds 3] [--passes 2]
                                         [--out benchmarks/results/decode_ab.json]

Recordings: the shipped ``datasets/default`` (36 frames, 2FSOOK, 600x800), and simulated ones
written once under ``benchmarks/data/decode_ab`` as ``.npy`` stacks: ``tone`` (24 frames, seed 5)
and ``phone-1080p`` (8 frames, 1080x1920 read out along columns, seed 5).

1. Same output: :func:`occjax.decode.decode_recording` of every recording with this checkout and
   with ``git archive REF`` (fresh processes); every LED record compared field by field: IDs,
   symbols, tracks, statuses and every other non-float field must be equal, floats are reported
   as their largest absolute difference per field (``center_px`` within 1e-9 px is required).
   ``--real``: also the two real Luxapose photos (``../shared/real``) as one 2-frame recording.
2. Speed: :func:`occjax.decode.frame.decode_frame_p` per frame (thread CPU time, one thread, and
   process CPU time, ``NAME:process``: a compiled program's XLA threads; ``NAME:process_mean`` the
   mean, which the throughput sees), median per recording, in
   alternating fresh processes (``--rounds`` x each tree).

``--current-env K=V`` / ``--baseline-env K=V`` (repeatable) set environment variables for one side
only, e.g. ``--baseline HEAD --baseline-env SOME_SWITCH=0 --current-env SOME_SWITCH=1``
(the NumPy and the compiled centre covariance of this checkout).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import pickle
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "benchmarks" / "data" / "decode_ab"
SIMULATED = {"tone": ("tone", 24), "phone-1080p": ("phone-1080p", 8)}

DUMP = r"""
import os, pickle, sys
for v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"): os.environ[v] = "1"
import cv2; cv2.setNumThreads(1)
from occjax.io import read_recording
from occjax.decode import decode_recording
out = {}
for r in sys.argv[2:]:
    res = decode_recording(read_recording(r))
    out[r] = [[{k: v for k, v in d.items() if k != "_tone"} for d in f["leds"]] for f in res.frames]
pickle.dump(out, open(sys.argv[1], "wb"))
"""

TIMER = r"""
import os, json, sys, time
for v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"): os.environ[v] = "1"
import cv2, numpy as np; cv2.setNumThreads(1)
from occjax.io import read_recording
from occjax.decode.frame import FrameParams, decode_frame_p
res = {}
for r in sys.argv[2:]:
    rec = read_recording(r); mod = rec.modulation
    p = FrameParams(row_time_s=rec.row_time_s, freqs_hz=tuple(mod.frequencies_hz), scheme=mod.name,
                    readout_axis=rec.readout_axis, exposure_s=rec.exposure_s,
                    **({"drift": mod.drift} if hasattr(mod, "drift") else {}))
    frames = [np.array(img) for _, img in rec.iter_frames()]
    for img in frames[:5]: decode_frame_p(img, p, return_rejected=True)
    ts, ps = [], []
    for _ in range(int(sys.argv[1])):
        for img in frames:
            c0, p0 = time.thread_time(), time.process_time()
            decode_frame_p(img, p, return_rejected=True)
            ts.append(time.thread_time() - c0); ps.append(time.process_time() - p0)
    res[os.path.basename(r)] = 1e3 * float(np.median(ts))
    res[os.path.basename(r) + ":process"] = 1e3 * float(np.median(ps))
    res[os.path.basename(r) + ":process_mean"] = 1e3 * float(np.mean(ps))
print(json.dumps(res))
"""


def recordings() -> list[Path]:
    out = [ROOT / "datasets" / "default"]
    for name, (scenario, n) in SIMULATED.items():
        path = DATA / name
        if not (path / "meta.json").is_file():
            cmd = [sys.executable, "-m", "occjax", "simulate", "--scenario", scenario, "--frames", str(n)]
            cmd += ["--seed", "5", "--npy", "--overwrite", "--out", str(path)]
            subprocess.run(cmd, check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
        out.append(path)
    return out


REAL = ROOT.parent / "shared" / "real" / "luxapose-chandelier0"


def real_recording() -> list[Path]:
    """The two Luxapose photos (``occjax.testing.luxapose``'s meta) as one 2-frame recording
    under ``benchmarks/data/decode_ab/real`` (compared, not timed); [] without the photos."""
    photos = sorted(REAL.glob("*.jpg")) if REAL.is_dir() else []
    if len(photos) < 2:
        return []
    from occjax.testing.luxapose import chandelier_meta

    meta = chandelier_meta([str(p) for p in photos])
    path = DATA / "real"
    path.mkdir(parents=True, exist_ok=True)
    (path / "meta.json").write_text(json.dumps(meta))
    return [path]


def compare(a: dict, b: dict) -> dict:
    """Largest absolute difference per float field; raises on any other difference."""
    worst: dict[str, float] = {}

    def walk(x, y, path):
        if isinstance(x, dict):
            if set(x) != set(y):
                raise AssertionError(f"{path}: fields differ: {sorted(set(x) ^ set(y))}")
            for k in x:
                walk(x[k], y[k], (*path, k))
        elif isinstance(x, list | tuple):
            if len(x) != len(y):
                raise AssertionError(f"{path}: {len(x)} vs {len(y)} entries")
            for u, v in zip(x, y, strict=True):
                walk(u, v, path)
        elif isinstance(x, float):
            d = 0.0 if (x == y or (math.isnan(x) and math.isnan(y))) else abs(x - y)
            key = "/".join(str(p) for p in path[1:])
            worst[key] = max(worst.get(key, 0.0), d)
        elif x != y:
            raise AssertionError(f"{path}: {x!r} vs {y!r}")

    n = 0
    for r in a:
        for i, (fa, fb) in enumerate(zip(a[r], b[r], strict=True)):
            walk(fa, fb, (Path(r).name, i))
            n += len(fa)
    return {"leds": n, "max_abs_diff": {k: v for k, v in worst.items() if v}}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", default="HEAD")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--passes", type=int, default=2)
    ap.add_argument("--current-env", action="append", default=[])
    ap.add_argument("--baseline-env", action="append", default=[])
    ap.add_argument("--real", action="store_true", help="also compare (not time) the two real Luxapose photos")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "decode_ab.json"))
    args = ap.parse_args()
    recs = [str(r) for r in recordings()]
    same_recs = recs + ([str(r) for r in real_recording()] if args.real else [])
    rev = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "--short", args.baseline], capture_output=True, text=True
    )
    with tempfile.TemporaryDirectory(prefix="bench_decode_ab-") as tmp:
        base = Path(tmp) / "baseline"
        base.mkdir()
        arch = subprocess.run(
            ["git", "-C", str(ROOT), "archive", args.baseline, "occjax"], capture_output=True, check=True
        )
        subprocess.run(["tar", "-x", "-C", str(base)], input=arch.stdout, check=True)
        trees = {"baseline": base, "current": ROOT}
        extra = {n: dict(kv.split("=", 1) for kv in getattr(args, f"{n}_env")) for n in trees}
        dumps = {}
        for name, tree in trees.items():
            env = {**os.environ, "PYTHONPATH": str(tree), **extra[name]}
            path = Path(tmp) / f"{name}.pkl"
            subprocess.run([sys.executable, "-c", DUMP, str(path), *same_recs], check=True, cwd=tree, env=env)
            dumps[name] = pickle.loads(path.read_bytes())
        same = compare(dumps["current"], dumps["baseline"])
        centre = max((v for k, v in same["max_abs_diff"].items() if "center_px" in k.split("/")), default=0.0)
        runs: dict = {n: [] for n in trees}
        for rnd in range(args.rounds):
            for name in list(trees) if rnd % 2 == 0 else list(trees)[::-1]:
                env = {**os.environ, "PYTHONPATH": str(trees[name]), **extra[name]}
                r = subprocess.run(
                    [sys.executable, "-c", TIMER, str(args.passes), *recs],
                    capture_output=True,
                    text=True,
                    check=True,
                    cwd=trees[name],
                    env=env,
                )
                runs[name].append(json.loads(r.stdout.strip().splitlines()[-1]))
                print(rnd, name, runs[name][-1], flush=True)
    best = {n: {k: min(r[k] for r in v) for k in v[0]} for n, v in runs.items()}
    result = {
        "baseline": rev.stdout.strip(),
        "env": extra,
        "load_avg": os.getloadavg(),
        "same_output": same,
        "centre_max_abs_diff_px": centre,
        "centres_within_1e-9_px": centre <= 1e-9,
        "cpu_ms_per_frame_best": best,
        "speedup_vs_baseline": {k: best["baseline"][k] / best["current"][k] for k in best["current"]},
        "runs": runs,
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps({k: v for k, v in result.items() if k != "runs"}, indent=1))


if __name__ == "__main__":
    main()

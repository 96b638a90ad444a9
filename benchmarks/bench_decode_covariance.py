"""The decoder's centre covariance: NumPy reference against the compiled program, per frame and
for the regions of several frames in one call.

    OMP_NUM_THREADS=1 XLA_FLAGS=--xla_cpu_multi_thread_eigen=false \\
        python benchmarks/bench_decode_covariance.py [--rec datasets/default] [--out ...]

Captures the inputs of :func:`occjax.decode.covariance.centre_covariance` while decoding the
recording, then times (process CPU, XLA's threads included; alternating, median of ``--rounds``)
(1) every captured call, NumPy vs compiled (``occjax.decode.covariance_jit``), and (2) the
regions of the first frame repeated 1, 4, 16 times in one call (what batching frames would give),
and checks that both give the same numbers. Writes benchmarks/results/decode_covariance.json.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import jax  # noqa: E402, F401  (imported first: the program's runtime is part of what is timed)

from occjax.decode import covariance as C  # noqa: E402
from occjax.decode.frame import FrameParams, decode_frame_p  # noqa: E402
from occjax.io import read_recording  # noqa: E402


def capture(rec_dir: str, n_frames: int) -> list:
    rec = read_recording(rec_dir)
    mod = rec.modulation
    p = FrameParams(
        row_time_s=rec.row_time_s,
        freqs_hz=tuple(mod.frequencies_hz),
        scheme=mod.name,
        readout_axis=rec.readout_axis,
        exposure_s=rec.exposure_s,
        **({"drift": mod.drift} if hasattr(mod, "drift") else {}),
    )
    calls, orig = [], C.centre_covariance

    def spy(*a, **k):
        calls.append(a)
        return orig(*a, **k)

    C.centre_covariance = spy
    try:
        for i, (_, img) in enumerate(rec.iter_frames()):
            if i >= n_frames:
                break
            decode_frame_p(np.array(img), p, return_rejected=True)
    finally:
        C.centre_covariance = orig
    return calls


def per_call_ms(calls, compiled: bool, reps: int = 3) -> float:
    C.COMPILED = compiled
    c0 = time.process_time()
    for _ in range(reps):
        for a in calls:
            C.centre_covariance(*a)
    return 1e3 * (time.process_time() - c0) / (reps * len(calls))


def tiled(a, n):
    V, bg, Fe, Wt, outlines, level, lsb = a
    cat = lambda x: np.concatenate([x] * n)  # noqa: E731
    return (cat(V), bg, cat(Fe), cat(Wt), list(outlines) * n, cat(level), lsb)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rec", default=str(ROOT / "datasets" / "default"))
    ap.add_argument("--frames", type=int, default=36)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "decode_covariance.json"))
    args = ap.parse_args()
    calls = capture(args.rec, args.frames)
    worst = 0.0
    for a in calls:  # same numbers (and every program compiled before timing)
        C.COMPILED = True
        S, sh = C.centre_covariance(*a)
        C.COMPILED = False
        Sr, shr = C.centre_covariance(*a)
        f = np.isfinite(Sr)
        worst = max(worst, float(np.max(np.abs(S[f] - Sr[f]), initial=0.0) / np.abs(Sr[f]).max(initial=1e-300)))
    res: dict = {"per_call_numpy": [], "per_call_compiled": []}
    batches = {n: tiled(calls[0], n) for n in (1, 4, 16)}
    for a in batches.values():
        for flag in (True, False):
            C.COMPILED = flag
            C.centre_covariance(*a)
    for rnd in range(args.rounds):
        for flag in (True, False) if rnd % 2 == 0 else (False, True):
            res["per_call_" + ("compiled" if flag else "numpy")].append(per_call_ms(calls, flag))
            for n, a in batches.items():
                C.COMPILED = flag
                c0 = time.process_time()
                for _ in range(20):
                    C.centre_covariance(*a)
                key = f"frames_x{n}_" + ("compiled" if flag else "numpy")
                res.setdefault(key, []).append(1e3 * (time.process_time() - c0) / (20 * n))
    out = {
        "recording": args.rec,
        "calls": len(calls),
        "regions_first_frame": len(calls[0][4]),
        "load_avg": os.getloadavg(),
        "xla_flags": os.environ.get("XLA_FLAGS"),
        "max_rel_diff_compiled_vs_numpy": worst,
        "ms_per_frame_process_cpu_median": {k: float(np.median(v)) for k, v in res.items()},
        "runs": res,
    }
    Path(args.out).write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps({k: v for k, v in out.items() if k != "runs"}, indent=1))


if __name__ == "__main__":
    main()

"""Decoder speed after the real-photo work (frame assignment, whole-extent measurement, scheme
protocol), same run as the decoder before it (git ``cbf21eb``):

1. ``datasets/default`` (36 600x800 frames, no halo): one-core CPU median of ``decode_frame_p``,
   this tree vs ``cbf21eb`` in alternating subprocesses (``bench_decode.bench_vs_baselines``);
2. the two Lumia 1020 photos (7712x4352 JPEG, ``../shared/real/luxapose-chandelier0``): decoding
   with ``whole_extent`` off and on, in process (JPEG decoding excluded).

Run single-threaded: ``python benchmarks/bench_decode_halo.py``; writes
benchmarks/results/bench_decode_halo.json.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_v] = "1"

import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))
cv2.setNumThreads(1)

import bench_decode  # noqa: E402

from occjax.decode.frame import FrameParams, decode_frame_p  # noqa: E402

PHOTOS = ROOT.parent / "shared" / "real" / "luxapose-chandelier0"


def main():
    res = {"load_avg_start": os.getloadavg()}
    frames, tr = bench_decode.default_frames()
    bench_decode.BASELINES["cbf21eb"] = "before the real-photo work (1.67 ms per frame in its session)"
    r = bench_decode.bench_vs_baselines(frames, tr, refs=("cbf21eb",), rounds=3, passes=3)
    res["default_recording"] = r
    b = r["baselines"].get("cbf21eb", {})
    print(f"datasets/default: {r['current_cpu_median_ms']:.2f} ms per frame (cbf21eb {b.get('cpu_median_ms', float('nan')):.2f} ms, "
          f"ratio {b.get('speedup', float('nan')):.2f})")  # fmt: skip
    photos = {}
    for name in sorted(p.name for p in PHOTOS.glob("*.jpg")) if PHOTOS.is_dir() else []:
        img = cv2.imread(str(PHOTOS / name))
        out = {}
        for whole in (False, True):
            p = FrameParams(row_time_s=21.035e-6, freqs_hz=(2000.0, 3000.0, 4000.0, 5000.0), scheme="tone",
                            readout_axis="cols", whole_extent=whole)  # fmt: skip
            decode_frame_p(img, p)
            ts = []
            for _ in range(5):
                c0 = time.thread_time()
                decode_frame_p(img, p)
                ts.append(time.thread_time() - c0)
            out["whole" if whole else "core"] = 1e3 * float(np.median(ts))
        photos[name] = out
        print(f"{name}: core only {out['core']:.0f} ms, whole extent {out['whole']:.0f} ms (CPU)")
    res["lumia_photos_ms"] = photos
    res["load_avg_end"] = os.getloadavg()
    out = ROOT / "benchmarks/results/bench_decode_halo.json"
    out.write_text(json.dumps(res, indent=1))
    print("wrote", out)


if __name__ == "__main__":
    main()

"""Frame storage for the simulator's frames: read time vs size, and the background read pool.

    python benchmarks/bench_io.py [--out benchmarks/results/io.json]

1. Formats: the 150 frames of a paper-table3 recording (600x800 8-bit grey, what ``occjax
   simulate`` writes) stored as PNG at every zlib level with OpenCV's default filter and with
   no filter, PNG with the RLE strategy, JPEG 95 (lossy, for reference), a raw-grey AVI (Y800) and
   one ``.npy`` stack read memory-mapped (the ``{"npy": ...}`` frames of
   ``docs/recording-format.md``). Per format: bytes per frame, and the one-core time to read a
   frame (``cv2.imread`` / ``VideoCapture.read`` / a copy out of the memory map), median over
   3 passes of all frames; lossless formats are checked bit-exact.
2. ``Recording.iter_frames(workers=k)`` + ``decode_frame`` of every frame: wall time per frame
   with k = 0 (read in the decoding thread), 1 and 2 background readers, PNG and ``.npy``.

Frames are read from the page cache (each file read once before timing): this is decoding cost,
not disk speed.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
REC = ROOT / "benchmarks" / "data" / "e2e" / "rec0"

PNG_VARIANTS = {f"png level {k}": [cv2.IMWRITE_PNG_COMPRESSION, k] for k in range(10)}
PNG_VARIANTS.update(
    {
        f"png level {k}, no filter": [
            cv2.IMWRITE_PNG_COMPRESSION,
            k,
            cv2.IMWRITE_PNG_FILTER,
            cv2.IMWRITE_PNG_FILTER_NONE,
        ]
        for k in (1, 3, 6)
    }
)
PNG_VARIANTS["png level 1, RLE"] = [
    cv2.IMWRITE_PNG_COMPRESSION,
    1,
    cv2.IMWRITE_PNG_STRATEGY,
    cv2.IMWRITE_PNG_STRATEGY_RLE,
]
PNG_VARIANTS["png OpenCV default"] = []


def _median_read(paths, read, passes=3):
    for p in paths:
        read(p)  # into the page cache
    per = []
    for _ in range(passes):
        t0 = time.thread_time()
        for p in paths:
            read(p)
        per.append((time.thread_time() - t0) / len(paths))
    return 1e3 * float(np.median(per))


def formats(frames: list[np.ndarray], tmp: Path) -> dict:
    out = {}
    for name, params in [*PNG_VARIANTS.items(), ("jpeg 95", [cv2.IMWRITE_JPEG_QUALITY, 95])]:
        ext = ".jpg" if name.startswith("jpeg") else ".png"
        d = tmp / name.replace(" ", "_").replace(",", "")
        d.mkdir()
        t0 = time.thread_time()
        paths = []
        for i, f in enumerate(frames):
            paths.append(str(d / f"{i:06d}{ext}"))
            cv2.imwrite(paths[-1], f, params)
        write_ms = 1e3 * (time.thread_time() - t0) / len(frames)
        back = cv2.imread(paths[0], cv2.IMREAD_UNCHANGED)
        out[name] = {
            "kib_per_frame": sum(os.path.getsize(p) for p in paths) / len(paths) / 1024,
            "read_ms": _median_read(paths, lambda p: cv2.imread(p, cv2.IMREAD_UNCHANGED)),
            "write_ms": write_ms,
            "lossless": bool(np.array_equal(back, frames[0])),
        }
    h, w = frames[0].shape
    avi = tmp / "y800.avi"
    vw = cv2.VideoWriter(str(avi), cv2.VideoWriter_fourcc(*"Y800"), 20, (w, h), False)
    for f in frames:
        vw.write(f)
    vw.release()

    def read_video(_):
        cap = cv2.VideoCapture(str(avi))
        n = 0
        while cap.read()[0]:
            n += 1
        cap.release()

    out["avi Y800 (raw grey)"] = {
        "kib_per_frame": avi.stat().st_size / len(frames) / 1024,
        "read_ms": _median_read([None], read_video) / len(frames),
        "lossless": True,
    }
    stack = tmp / "frames.npy"
    np.save(stack, np.stack(frames))
    mm = np.load(stack, mmap_mode="r")
    out["npy stack, memory-mapped"] = {
        "kib_per_frame": stack.stat().st_size / len(frames) / 1024,
        "read_ms": _median_read(range(len(frames)), lambda i: np.array(mm[i])),
        "lossless": bool(np.array_equal(mm[0], frames[0])),
    }
    return out


POOL = r"""
import json, sys, time
import cv2, numpy as np
cv2.setNumThreads(1)
from occjax.io import read_recording
from occjax.decode import decode_frame
rec = read_recording(sys.argv[1]); workers = int(sys.argv[2])
p = dict(row_time_s=rec.row_time_s)
for i, img in rec.iter_frames(workers=workers):  # page cache + warm-up
    if i == 5: break
decode_frame(rec.read_frame(0), **p)
best = 1e9
for _ in range(3):
    t0 = time.perf_counter()
    for i, img in rec.iter_frames(workers=workers):
        decode_frame(img, **p)
    best = min(best, (time.perf_counter() - t0) / rec.n_frames)
print(json.dumps({"ms_per_frame": 1e3 * best}))
"""


def pool(rec_png: Path, rec_npy: Path) -> dict:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}
    out = {}
    for name, rec in (("png", rec_png), ("npy", rec_npy)):
        for k in (0, 1, 2):
            r = subprocess.run([sys.executable, "-c", POOL, str(rec), str(k)], capture_output=True, text=True, env=env)
            if r.returncode:
                raise RuntimeError(r.stderr[-2000:])
            out[f"{name}, {k} reader(s)"] = json.loads(r.stdout.strip().splitlines()[-1])["ms_per_frame"]
            print(name, k, out[f"{name}, {k} reader(s)"], flush=True)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "io.json"))
    args = ap.parse_args()
    cv2.setNumThreads(1)
    from occjax.io import read_recording, write_recording

    if not (REC / "meta.json").is_file():
        sys.exit(f"{REC} missing: run benchmarks/bench_e2e.py once (it simulates the recordings)")
    rec = read_recording(REC)
    frames = [rec.read_frame(i) for i in range(rec.n_frames)]
    result = {"machine": {"python": platform.python_version(), "opencv": cv2.__version__, "load_avg": os.getloadavg()}}
    with tempfile.TemporaryDirectory() as tmp:
        result["formats"] = formats(frames, Path(tmp))
        for k, v in result["formats"].items():
            print(f"{k:28s} {v['kib_per_frame']:7.1f} KiB  read {v['read_ms']:6.2f} ms", flush=True)
        npy = Path(tmp) / "rec-npy"
        meta = {k: v for k, v in rec.meta.items() if k not in ("format", "frames")}
        write_recording(npy, meta, frames, frame_format="npy")
        result["iter_frames_plus_decode_ms_per_frame"] = pool(REC, npy)
    result["machine"]["load_avg_end"] = os.getloadavg()
    Path(args.out).write_text(json.dumps(result, indent=1) + "\n")
    print("wrote", args.out)


if __name__ == "__main__":
    main()

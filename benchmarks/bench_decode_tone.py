"""Tone decoding speed, this tree against another checkout in the same run (alternating
subprocesses, one core): one-core CPU median of ``decode_frame_p`` (scheme ``tone``) on

1. the two Lumia 1020 photos (7712x4352 JPEG, ``../shared/real/luxapose-chandelier0``, whole
   extent on; JPEG decoding excluded);
2. a 600x1040 render of the 5-tone rig (``tests/_stripes.py``, 5 LEDs of radius 20 px, Lumia line
   time, clipped 1.5x, gamma 2.2, JPEG 90).

Usage: python benchmarks/bench_decode_tone.py --base /path/to/other/checkout [--rounds 3]
Writes benchmarks/results/bench_decode_tone.json.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_v] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
PHOTOS = ROOT.parent / "shared" / "real" / "luxapose-chandelier0"
TR = 21.035e-6

_CHILD = r"""
import sys, time, json
sys.path.insert(0, sys.argv[1]); sys.path.insert(1, sys.argv[2] + "/tests")
import cv2, numpy as np
cv2.setNumThreads(1)
from pathlib import Path
from _stripes import Led, render
from occjax.decode.frame import FrameParams, decode_frame_p
tr, reps = 21.035e-6, int(sys.argv[3])
def med(img, p):
    decode_frame_p(img, p)
    ts = []
    for _ in range(reps):
        c0 = time.thread_time(); decode_frame_p(img, p); ts.append(time.thread_time() - c0)
    return 1e3 * float(np.median(ts))
out = {}
for f in sorted(Path(sys.argv[4]).glob("*.jpg")):
    p = FrameParams(row_time_s=tr, freqs_hz=(2000.0, 3000.0, 4000.0, 5000.0), scheme="tone", readout_axis="cols")
    out[f.name] = med(cv2.imread(str(f)), p)
xy = [(200.0, 160.0), (520.0, 170.0), (840.0, 150.0), (330.0, 440.0), (700.0, 450.0)]
tones = (2000.0, 2500.0, 3000.0, 3500.0, 4000.0)
leds = [Led(c, 20, brightness=1.5, freq_hz=f, phase=0.1 * k) for k, (c, f) in enumerate(zip(xy, tones))]
img = render((600, 1040), leds, row_time_s=tr, exposure_s=1e-4, background=0.01, jpeg_quality=90, gamma=2.2, seed=0)
out["render_5tone_600x1040"] = med(img, FrameParams(row_time_s=tr, freqs_hz=tones, scheme="tone"))
print(json.dumps(out))
"""


def _run(code: Path, reps: int) -> dict:
    r = subprocess.run([sys.executable, "-c", _CHILD, str(code), str(ROOT), str(reps), str(PHOTOS)],
                       capture_output=True, text=True, check=True)  # fmt: skip
    return json.loads(r.stdout.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", required=True, help="the other checkout (its occjax is imported)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/bench_decode_tone.json"))
    args = ap.parse_args()
    runs = {"this": [], "base": []}
    for _ in range(args.rounds):
        for name, code in (("this", ROOT), ("base", Path(args.base))):
            runs[name].append(_run(code, args.reps))
    res = {"base": str(Path(args.base).resolve()), "load_avg": os.getloadavg(), "runs": runs, "median_ms": {}}
    for key in runs["this"][0]:
        a = sorted(r[key] for r in runs["this"])[len(runs["this"]) // 2]
        b = sorted(r[key] for r in runs["base"])[len(runs["base"]) // 2]
        res["median_ms"][key] = {"this": a, "base": b, "ratio": a / b}
        print(f"{key}: this {a:.1f} ms, base {b:.1f} ms, ratio {a / b:.2f}")
    Path(args.out).write_text(json.dumps(res, indent=1))
    print("wrote", args.out)


if __name__ == "__main__":
    main()

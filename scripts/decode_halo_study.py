"""Band frequency error versus LED image size: the core alone against the whole extent (core + halo).

Renders: the independent ``tests/_stripes.py`` renderer with veiling glare (a share of each LED's
light spread by a long-tailed Moffat PSF before the line's modulation), a 5-tone beacon rig
(2/2.5/3/3.5/4 kHz, each tone off its nominal by N(0, 0.4 %)), the Lumia 1020's line time
(21.035 us), exposure 1/10000 s, LED 1.5x full scale (clipped core), gamma 2.2, JPEG 90. The LED
radius stands for the distance (r = f d / (2 D)); per radius and setting, ``--renders`` frames of
5 LEDs. Each render is a one-frame recording decoded by ``decode_recording`` with ``whole_extent``
off and on; the error is against the LED's true tone; "IDs" are the decoder's own (the frame
assignment at confidence >= 0.99), "wrong" the LEDs given another LED's ID.

Usage: OMP_NUM_THREADS=1 python scripts/decode_halo_study.py [--renders 6]
Writes benchmarks/results/decode_halo_study.json and docs/figures/decode_halo_freq_error.png.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from _stripes import Led, render  # noqa: E402

from occjax.decode import decode_recording  # noqa: E402
from occjax.io import read_recording, write_recording  # noqa: E402

TR = 21.035e-6
TONES = [2000.0, 2500.0, 3000.0, 3500.0, 4000.0]
XY = [(200.0, 160.0), (520.0, 170.0), (840.0, 150.0), (330.0, 440.0), (700.0, 450.0)]
RADII = [8, 10, 12, 14, 17, 20, 25, 30]
GLARE = (0.3, 6.0, 150.0)


def one(radius, seed, tmp):
    rng = np.random.default_rng(seed)
    leds = [
        Led(c, radius, brightness=1.5, freq_hz=f * (1 + rng.normal(0, 0.004)), phase=rng.uniform())
        for c, f in zip(XY, TONES, strict=True)
    ]
    img = render((600, 1040), leds, row_time_s=TR, exposure_s=1e-4, glare=GLARE, background=0.01,
                 jpeg_quality=90, gamma=2.2, seed=seed)  # fmt: skip
    meta = {
        "camera": {"width": 1040, "height": 600, "row_time_s": TR, "exposure_s": 1e-4},
        "modulation": {"scheme": "tone"},
        "leds": [{"id": k, "position_m": [0.5 * k, 0.0, 2.0], "tone_hz": f} for k, f in enumerate(TONES)],
    }
    rec = read_recording(write_recording(Path(tmp) / f"r{radius}s{seed}", meta, [img]))
    out = {}
    for whole in (False, True):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            dec = decode_recording(rec, min_led_px=min(10, radius), whole_extent=whole).frames[0]["leds"]
        got = []
        for led in leds:
            d = [np.hypot(o["center_px"][0] - led.center[0], o["center_px"][1] - led.center[1]) for o in dec]
            got.append(dec[int(np.argmin(d))] if d and min(d) < 2.0 else None)
        out["whole" if whole else "core"] = {
            "rel_err": [
                None if o is None else o["freq_hz"] / led.freq_hz - 1 for o, led in zip(got, leds, strict=True)
            ],
            "lines": [None if o is None else o["band_lines"][2] for o in got],
            "core_lines": [None if o is None else o["core_lines"][2] for o in got],
            "ids": [None if o is None else o["id"] for o in got],
        }
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--renders", type=int, default=6)
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/decode_halo_study.json"))
    ap.add_argument("--fig", default=str(ROOT / "docs/figures/decode_halo_freq_error.png"))
    args = ap.parse_args()
    rows = []
    tmp = tempfile.mkdtemp()
    for r in RADII:
        res = [one(r, 1000 * r + i, tmp) for i in range(args.renders)]
        row = {"radius_px": r, "f0_periods_core": 2 * r * TONES[0] * TR}
        for m in ("core", "whole"):
            e = np.array([x for q in res for x in q[m]["rel_err"] if x is not None])
            ids = [x for q in res for x in q[m]["ids"]]
            truth = list(range(5)) * len(res)
            row[m] = {
                "rms_rel_err": float(np.sqrt(np.mean(e**2))) if e.size else None,
                "p95_abs_rel_err": float(np.percentile(np.abs(e), 95)) if e.size else None,
                "detected": int(e.size),
                "ids_right": int(sum(a == b for a, b in zip(ids, truth, strict=True))),
                "ids_wrong": int(sum(a is not None and a != b for a, b in zip(ids, truth, strict=True))),
                "unassigned": int(sum(a is None for a in ids)),
                "median_lines": float(np.median([x for q in res for x in q[m]["lines"] if x is not None])),
            }
        row["n_leds"] = 5 * len(res)
        rows.append(row)
        print(
            f"r {r:3d} px ({row['f0_periods_core']:.2f} f0 periods): core rms {row['core']['rms_rel_err']:.4f} "
            f"IDs {row['core']['ids_right']}/{row['n_leds']} wrong {row['core']['ids_wrong']} | whole rms "
            f"{row['whole']['rms_rel_err']:.4f} IDs {row['whole']['ids_right']}/{row['n_leds']} wrong "
            f"{row['whole']['ids_wrong']} lines {row['whole']['median_lines']:.0f}",
            flush=True,
        )
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps({"setup": __doc__.split("\n\n")[1], "rows": rows}, indent=1))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    x = [r["f0_periods_core"] for r in rows]
    for m, lab in (("core", "core only (disc)"), ("whole", "whole extent (core + halo)")):
        ax.semilogy(x, [r[m]["rms_rel_err"] for r in rows], "o-", label=lab)
    ax.axhline(0.5 * (2500 / 2000 - 1), color="gray", ls=":", lw=1)
    ax.text(x[0], 0.5 * (2500 / 2000 - 1) * 1.1, "half the 2/2.5 kHz spacing", fontsize=8, color="gray")
    ax.set_xlabel("periods of 2 kHz across the core (LED diameter x f0 x t_r)")
    ax.set_ylabel("rms relative frequency error")
    ax.set_title("5-tone rig with veiling glare (tests/_stripes.py), Lumia t_r")
    ax.legend()
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(args.fig, dpi=110)
    print("wrote", args.out, args.fig)


if __name__ == "__main__":
    main()

"""Decoder speed (one core) and the band-frequency estimator choice.

1. Median time of ``decode_frame`` on a 600x800 paper-table3 frame (simulator: 4 OCC + 2
   illumination LEDs) and over all 36 frames of the shipped ``datasets/default``, against the
   paper's real-time budget of 50 ms per frame (20 fps) and our 2 ms target, with same-run
   ratios against earlier decoders (``BASELINES``, alternating subprocesses). Wall-clock and
   thread-CPU time are both reported (this machine is shared: the CPU time is the one-core cost,
   the wall time includes waiting for the core).
2. A 7712x4352 JPEG frame: JPEG decoding (cv2.imdecode) and decoding proper, separately.
3. Time versus resolution (the paper's Fig. 23): the same scene scaled from 480x640 to 4352x7712,
   LED size and line count scaled with it (read-out time of the frame fixed at 25 ms).
4. Estimator: least-squares band spectrum (ours) vs stripe-width counting (the paper's idea:
   mean spacing of mid-level crossings) on the same band profiles, over LED sizes and JPEG:
   relative frequency error and symbol decision errors.

Run single-threaded: ``python benchmarks/bench_decode.py`` (sets the thread env vars itself).
Writes benchmarks/results/bench_decode.json. ``--recording-only`` stops after part 1 and writes
benchmarks/results/bench_decode_recording.json; ``--refs=REF,REF`` picks the baselines.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_v] = "1"

import json  # noqa: E402
import platform  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))
cv2.setNumThreads(1)

from _stripes import Led, render  # noqa: E402

from occjax.decode.frame import FrameParams, decode_frame_p, measure_regions  # noqa: E402
from occjax.decode.frequency import frequency_grid, pad_batch, peak_frequency, stripe_count_frequency  # noqa: E402
from occjax.decode.regions import prepare  # noqa: E402


def timeit(fn, n):
    wall, cpu = [], []
    fn()
    for _ in range(n):
        t0, c0 = time.perf_counter(), time.thread_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)
    return {
        "wall_median_ms": 1e3 * float(np.median(wall)),
        "wall_min_ms": 1e3 * float(np.min(wall)),
        "cpu_median_ms": 1e3 * float(np.median(cpu)),
        "n": n,
    }


# same-run baselines: earlier decoders, timed in alternating subprocesses on the same frames
BASELINES = {
    "a42a31b": "before the call-overhead work (2.7-2.8 ms per 600x800 frame)",
    "b43079f": "end of the previous session (2.12 ms per frame)",
    "8cd8b0f": "main before the per-LED centre covariance (occjax.decode.covariance)",
}

_TIMER = """
import os, sys, json, time
sys.path.insert(0, sys.argv[1])
import cv2, numpy as np
cv2.setNumThreads(1)
import occjax
from occjax.decode.frame import FrameParams, decode_frame_p
frames = np.load(sys.argv[2]); p = FrameParams(row_time_s=float(sys.argv[3]), min_led_px=float(sys.argv[5]))
for img in frames:
    for _ in range(3): decode_frame_p(img, p)
ts = []
for _ in range(int(sys.argv[4])):
    for img in frames:
        c0 = time.thread_time(); decode_frame_p(img, p); ts.append(time.thread_time() - c0)
print(json.dumps({"cpu_median_ms": 1e3 * float(np.median(ts)), "cpu_min_ms": 1e3 * float(np.min(ts))}))
"""


def bench_vs_baselines(frames, row_time_s, refs=tuple(BASELINES), rounds=4, passes=5, min_led_px=20.0):
    """One-core CPU median of decode_frame_p over ``frames`` (N, H, W), this tree vs the decoder at
    each git ref, in alternating subprocesses (the same load for all). Refs that cannot be checked
    out are skipped."""
    with tempfile.TemporaryDirectory() as tmp:
        trees = {}
        for ref in refs:
            arch = subprocess.run(["git", "-C", str(ROOT), "archive", ref, "occjax"], capture_output=True)
            if arch.returncode != 0:
                print(f"baseline {ref} skipped:", arch.stderr.decode().strip())
                continue
            d = Path(tmp) / ref
            d.mkdir()
            subprocess.run(["tar", "-x", "-C", str(d)], input=arch.stdout, check=True)
            trees[ref] = str(d)
        trees["current"] = str(ROOT)
        stack = Path(tmp) / "frames.npy"
        np.save(stack, np.asarray(frames))
        runs = {name: [] for name in trees}
        for _ in range(rounds):
            for name, tree in trees.items():
                out = subprocess.run(
                    [sys.executable, "-c", _TIMER, tree, str(stack), repr(row_time_s), str(passes), repr(min_led_px)],
                    capture_output=True,
                    text=True,
                    check=True,
                )
                runs[name].append(json.loads(out.stdout.strip().splitlines()[-1])["cpu_median_ms"])
    cur, cur_best = float(np.median(runs["current"])), float(np.min(runs["current"]))
    res = {"frames": len(frames), "current_cpu_median_ms": cur, "current_cpu_best_ms": cur_best, "baselines": {}}
    for ref in trees:
        if ref == "current":
            continue
        b, bb = float(np.median(runs[ref])), float(np.min(runs[ref]))
        # the machine is shared: the least-disturbed process of each (min over rounds) is the cleaner ratio
        res["baselines"][ref] = {
            "what": BASELINES[ref],
            "cpu_median_ms": b,
            "cpu_best_ms": bb,
            "speedup": b / cur,
            "speedup_best": bb / cur_best,
        }
    res["runs"] = runs
    return res


def default_frames():
    """The shipped recording (datasets/default: 36 frames, paper-table3, 600x800)."""
    from occjax.io import read_recording

    rec = read_recording(ROOT / "datasets" / "default")
    return np.stack([img for _, img in rec.iter_frames()]), rec.row_time_s


def paper_frame():
    from occjax.sim import Simulation

    sim = Simulation("paper-table3", n_frames=1, seed=0)
    img, _ = sim.frame(0)
    return img, sim.camera.row_time_s


def scaled_scene(h, w, seed=0):
    """The paper-like scene scaled to (h, w): 4 OCC LEDs ~ h/11 px across, 2 steady; 25 ms read-out."""
    s = h / 600.0
    tr = 0.025 / h
    rng = np.random.default_rng(seed)
    cs = [(220, 190), (550, 190), (220, 415), (550, 415)]
    leds = [
        Led(
            (x * w / 800, y * h / 600),
            27 * s,
            freq_hz=(2000.0, 4000.0)[k % 2],
            phase=rng.uniform(),
        )
        for k, (x, y) in enumerate(cs)
    ]
    leds += [Led((385 * w / 800, 190 * h / 600), 27 * s), Led((385 * w / 800, 415 * h / 600), 27 * s)]
    return leds, tr


def bench_resolution(sizes, n_rep):
    out = []
    for h, w in sizes:
        leds, tr = scaled_scene(h, w)
        img = render((h, w), leds, row_time_s=tr, exposure_s=1 / 8000, blur_sigma=0.7 * h / 600, seed=1)
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])
        dec = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
        p = FrameParams(row_time_s=tr, min_led_px=max(20.0, 20.0 * h / 600 * 0.5))
        found = decode_frame_p(dec, p)
        n = max(3, n_rep // max(1, (h * w) // (600 * 800)))
        t_dec = timeit(lambda dec=dec, p=p: decode_frame_p(dec, p), n)
        t_jpg = timeit(lambda buf=buf: cv2.imdecode(buf, cv2.IMREAD_UNCHANGED), n)
        row = {
            "height": h,
            "width": w,
            "megapixels": h * w / 1e6,
            "leds_found": len(found),
            "decode": t_dec,
            "jpeg_decode": t_jpg,
        }
        print(
            f"{h:5d}x{w:<5d} leds {len(found)}  decode cpu {t_dec['cpu_median_ms']:7.2f} ms "
            f"(wall {t_dec['wall_median_ms']:7.2f})  jpeg decode cpu {t_jpg['cpu_median_ms']:7.2f} ms"
        )
        out.append(row)
    return out


def bench_estimator(n_per=40):
    """LS spectrum vs stripe counting on identical profiles."""
    tr = 1 / 24000
    rows = []
    for diam in (14, 20, 30, 50, 100):
        for q in (None, 70):
            err_ls, err_sc, dec_ls, dec_sc, t_ls, t_sc = [], [], [], [], 0.0, 0.0
            rng = np.random.default_rng(diam)
            for k in range(n_per):
                f = (2000.0, 4000.0)[k % 2]
                img = render(
                    leds=[Led((400, 300), diam / 2, freq_hz=f, phase=rng.uniform())],
                    row_time_s=tr,
                    jpeg_quality=q,
                    seed=k,
                )
                g, sc = prepare(img)
                items, _, _ = measure_regions(g, 6.0, 10.0, sc)
                if not items:
                    continue
                T, Y, W = pad_batch(items[:1])
                t0 = time.thread_time()
                nu, *_ = peak_frequency(T, Y, W, frequency_grid(0.3 * 2000 * tr, 0.5, T.shape[1], 2.0))
                t_ls += time.thread_time() - t0
                t0 = time.thread_time()
                nu_sc = stripe_count_frequency(items[0][1])
                t_sc += time.thread_time() - t0
                f_ls, f_sc = nu[0] / tr, nu_sc / tr
                err_ls.append(f_ls / f - 1)
                err_sc.append(f_sc / f - 1 if np.isfinite(f_sc) else np.nan)
                dec_ls.append(int(abs(np.log(f_ls / 2000)) > abs(np.log(f_ls / 4000))) != k % 2)
                dec_sc.append(
                    (not np.isfinite(f_sc)) or int(abs(np.log(f_sc / 2000)) > abs(np.log(f_sc / 4000))) != k % 2
                )
            e1, e2 = np.array(err_ls), np.array(err_sc)
            row = {
                "led_diameter_px": diam,
                "jpeg": q,
                "n": len(e1),
                "ls_rms_rel_err": float(np.sqrt(np.mean(e1**2))),
                "count_rms_rel_err": float(np.sqrt(np.nanmean(e2**2))) if np.isfinite(e2).any() else None,
                "count_failed": int(np.isnan(e2).sum()),
                "ls_decision_errors": int(np.sum(dec_ls)),
                "count_decision_errors": int(np.sum(dec_sc)),
                "ls_us": 1e6 * t_ls / max(len(e1), 1),
                "count_us": 1e6 * t_sc / max(len(e1), 1),
            }
            print(
                f"diam {diam:3d} jpeg {q!s:>4}: LS rms {row['ls_rms_rel_err']:.4f} "
                f"dec.err {row['ls_decision_errors']:2d} | count rms {row['count_rms_rel_err']} "
                f"failed {row['count_failed']} dec.err {row['count_decision_errors']:2d}"
            )
            rows.append(row)
    return rows


def main():
    quick = "--quick" in sys.argv
    res = {
        "machine": platform.processor() or platform.machine(),
        "python": platform.python_version(),
        "cv2": cv2.__version__,
        "load_avg": os.getloadavg(),
    }
    img, tr = paper_frame()
    p = FrameParams(row_time_s=tr)
    found = decode_frame_p(img, p)
    t = timeit(lambda: decode_frame_p(img, p), 50 if quick else 300)
    budget = 50.0
    res["paper_600x800"] = {
        "leds_found": len(found),
        **t,
        "paper_budget_ms": budget,
        "target_ms": 2.0,
        "speedup_vs_budget_cpu": budget / t["cpu_median_ms"],
    }
    print(
        f"600x800 paper-table3: {len(found)} LEDs, decode cpu median {t['cpu_median_ms']:.2f} ms, "
        f"wall median {t['wall_median_ms']:.2f} ms (min {t['wall_min_ms']:.2f}); "
        f"budget 50 ms -> x{budget / t['cpu_median_ms']:.0f}"
    )
    # every frame of the shipped recording, each decoded `passes` times: the median over all
    frames, trd = default_frames()
    pd = FrameParams(row_time_s=trd)
    ts_all, per_frame = [], []
    for img in frames:
        decode_frame_p(img, pd)
    for img in frames:
        tf = timeit(lambda img=img: decode_frame_p(img, pd), 5 if quick else 20)
        per_frame.append(tf["cpu_median_ms"])
    for _ in range(3 if quick else 10):
        for img in frames:
            c0 = time.thread_time()
            decode_frame_p(img, pd)
            ts_all.append(time.thread_time() - c0)
    res["default_recording"] = {
        "frames": len(frames),
        "cpu_median_ms": 1e3 * float(np.median(ts_all)),
        "cpu_p90_ms": 1e3 * float(np.percentile(ts_all, 90)),
        "per_frame_median_ms_max": float(np.max(per_frame)),
        "per_frame_median_ms_min": float(np.min(per_frame)),
        "target_ms": 2.0,
    }
    r = res["default_recording"]
    print(
        f"datasets/default, {len(frames)} frames: decode cpu median {r['cpu_median_ms']:.2f} ms "
        f"(90th pct {r['cpu_p90_ms']:.2f}; per-frame medians {r['per_frame_median_ms_min']:.2f}-"
        f"{r['per_frame_median_ms_max']:.2f} ms), target 2 ms"
    )
    refs = tuple(BASELINES)
    for a in sys.argv:
        if a.startswith("--refs="):
            refs = tuple(a.split("=", 1)[1].split(","))
    if "--no-baseline" not in sys.argv:
        cmp = bench_vs_baselines(frames, trd, refs=refs, rounds=2 if quick else 5, passes=2 if quick else 5)
        res["default_recording"]["vs_baselines"] = cmp
        for ref, b in cmp["baselines"].items():
            print(
                f"same run, alternating processes, {cmp['frames']} frames: {ref} ({b['what']}) "
                f"{b['cpu_median_ms']:.2f} ms vs current {cmp['current_cpu_median_ms']:.2f} ms -> x{b['speedup']:.2f} "
                f"(best process: {b['cpu_best_ms']:.2f} vs {cmp['current_cpu_best_ms']:.2f} ms, x{b['speedup_best']:.2f})"
            )
    if "--recording-only" in sys.argv:  # the 600x800 numbers alone, in their own file
        out = ROOT / "benchmarks" / "results" / "bench_decode_recording.json"
        out.write_text(json.dumps(res, indent=1) + "\n")
        return
    # 7712 x 4352 JPEG
    h, w = 4352, 7712
    leds, trh = scaled_scene(h, w)
    big = render((h, w), leds, row_time_s=trh, exposure_s=1 / 8000, blur_sigma=2.0, seed=3)
    ok, buf = cv2.imencode(".jpg", big, [cv2.IMWRITE_JPEG_QUALITY, 90])
    dec = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    pb = FrameParams(row_time_s=trh, min_led_px=60.0)
    fb = decode_frame_p(dec, pb)
    n = 3 if quick else 10
    res["jpeg_7712x4352"] = {
        "leds_found": len(fb),
        "led_diameter_px": 2 * leds[0].radius,
        "decode": timeit(lambda: decode_frame_p(dec, pb), n),
        "jpeg_decode": timeit(lambda: cv2.imdecode(buf, cv2.IMREAD_UNCHANGED), n),
        "jpeg_bytes": int(buf.size),
    }
    r = res["jpeg_7712x4352"]
    print(
        f"7712x4352 JPEG: {len(fb)} LEDs, decode cpu {r['decode']['cpu_median_ms']:.1f} ms, "
        f"JPEG decoding cpu {r['jpeg_decode']['cpu_median_ms']:.1f} ms (separate)"
    )
    if "--no-baseline" not in sys.argv:
        cmp = bench_vs_baselines(dec[None], trh, rounds=2 if quick else 4, passes=2 if quick else 5, min_led_px=60.0)
        r["vs_baselines"] = cmp
        for ref, b in cmp["baselines"].items():
            print(
                f"  same run: {ref} {b['cpu_median_ms']:.1f} ms vs current {cmp['current_cpu_median_ms']:.1f} ms "
                f"-> x{b['speedup']:.2f} (best process x{b['speedup_best']:.2f})"
            )
    sizes = [(480, 640), (600, 800), (720, 1280), (1080, 1920), (2160, 3840), (3000, 4000), (4352, 7712)]
    res["resolution_curve"] = bench_resolution(sizes if not quick else sizes[:3], 30 if quick else 100)
    res["estimator"] = bench_estimator(10 if quick else 40)
    out = ROOT / "benchmarks" / "results" / "bench_decode.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=1) + "\n")
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        rc = res["resolution_curve"]
        mp = [x["megapixels"] for x in rc]
        fig, ax = plt.subplots(figsize=(5, 3.5))
        ax.loglog(mp, [x["decode"]["cpu_median_ms"] for x in rc], "o-", label="occjax decode (1 core)")
        ax.loglog(mp, [x["jpeg_decode"]["cpu_median_ms"] for x in rc], "s--", label="JPEG decoding (cv2)")
        ax.axhline(50, color="r", lw=0.8, label="paper budget 50 ms (20 fps)")
        ax.set_xlabel("megapixels")
        ax.set_ylabel("ms per frame")
        ax.legend(fontsize=7)
        fig.tight_layout()
        (ROOT / "docs" / "figures").mkdir(parents=True, exist_ok=True)
        fig.savefig(ROOT / "docs" / "figures" / "decode_time_vs_resolution.png", dpi=110)
    except Exception as exc:  # plotting is optional
        print("plot skipped:", exc)
    print("wrote", out)


if __name__ == "__main__":
    main()

"""Confidently-wrong per-frame fixes of a moving camera whose IMU is in degrees (issue 12): a sweep
of synthetic 3-LED rolling-shutter walks (seeds x walking speeds x LED layouts) through
``locate_recording(per_frame=True)``; per configuration the frames ``ok`` with an error above
max(5 sigma, 2 cm) (the acceptance: 0), and the statuses.

The walk is rendered independently of the code under test: each LED imaged at the pose of its own
row time (scipy Slerp / linear between the frame's start pose and the next one's, the time solved
by fixed-point iteration, cv2.projectPoints), 0.05 px Gaussian noise; the IMU's roll/pitch are the
true ones in degrees, read as radians. With 3 LEDs and the focal known the image alone tests
nothing; only the rolling-shutter motion (from the neighbouring fixes) and the IMU give
redundancy.

    nice -n 10 python scripts/onesided_motion_sweep.py            # 3 seeds x 3 speeds x 3 layouts
    nice -n 10 python scripts/onesided_motion_sweep.py --quick    # 1 x 3 x 3
    nice -n 10 python scripts/onesided_motion_sweep.py --radians  # the same walks, IMU in radians (cost)
    nice -n 10 python scripts/onesided_motion_sweep.py --walks    # cost on the clean paper-walk renders

``--walks``: the clean paper-walk (120 frames) and paper-walk-1mps (80) renders of
scripts/model_check_faults.py, ``--per-frame``; the frames the motion test (``motion_tested``)
made ``unverified`` are counted apart (``ok`` without it: same run), and datasets/default on both paths.

Prints a table and writes docs/results/onesided_motion_sweep.json (``--out`` to change).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import types
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # this checkout's occjax, not an installed one
OUT = ROOT / "docs" / "results" / "onesided_motion_sweep.json"

from occjax.testing.rs_walk import CX, CY, EXP_S, F_PX, FPS, LEDS, ROW_S, H, W, rolling_shutter_render  # noqa: E402

LAYOUTS = [(1, 2, 3), (0, 1, 2), (0, 3, 4)]
SPEEDS = [0.5, 1.2, 2.0]  # m/s along x
SEEDS = [0, 1, 2]
TILT_DEG = (1.5, 0.7)


def walk(n, rng, speed, tilt_deg=TILT_DEG):
    """n frame-start poses (R world->camera (n, 3, 3), C (n, 3) m): ``speed`` m/s along x, a
    sideways sway, roll and pitch oscillating with amplitudes ``tilt_deg``, yaw 2 deg per frame."""
    from occjax.geometry.rotation import attitude_to_R_wc

    span = speed * (n - 1) / FPS
    C = np.zeros((n, 3))
    C[:, 0] = np.linspace(-span / 2, span / 2, n) + 0.01 * rng.standard_normal(n)
    C[:, 1] = 0.2 * np.sin(np.arange(n) / 3.0)
    C[:, 2] = 1.2 + 0.02 * rng.standard_normal(n)
    R = np.empty((n, 3, 3))
    rp = np.empty((n, 2))
    for i in range(n):
        rp[i] = tilt_deg[0] * np.sin(i / 2.0), tilt_deg[1] * np.cos(i / 2.5)
        roll, pitch, yaw = np.deg2rad([rp[i, 0], rp[i, 1], 10.0 + 2.0 * i])
        R[i] = np.asarray(attitude_to_R_wc(roll, pitch, yaw)).T
    return R, C, rp


def synthetic_recording(layout=(1, 2, 3), n=20, seed=0, speed=1.2, sigma_px=0.05, degrees=True):
    """(rec, decoded): a stand-in for :class:`occjax.io.Recording` and its
    :class:`occjax.decode.DecodeResult`, the input of ``locate_recording(rec, decoded=...)``."""
    from occjax.decode import DecodeResult

    rng = np.random.default_rng(seed)
    R, C, rp_deg = walk(n + 1, rng, speed)
    t = np.arange(n + 1) / FPS
    leds = LEDS[list(layout)]
    uv = rolling_shutter_render(R, C, t, leds) + sigma_px * rng.standard_normal((n, len(leds), 2))
    frames = [
        {
            "index": i,
            "leds": [
                {"id": int(k), "center_px": uv[i, j].tolist(), "center_cov_px2": (sigma_px**2 * np.eye(2)).tolist()}
                for j, k in enumerate(layout)
            ],
        }
        for i in range(n)
    ]
    rp = rp_deg[:n] if degrees else np.deg2rad(rp_deg[:n])
    imu = np.rec.fromarrays([np.arange(n), rp[:, 0], rp[:, 1]], names="frame,roll_rad,pitch_rad")
    truth = np.rec.fromarrays([np.arange(n), *C[:n].T], names="frame,x_m,y_m,z_m")
    led_map = {i: LEDS[i].copy() for i in range(len(LEDS))}
    rec = types.SimpleNamespace(
        row_time_s=ROW_S, exposure_s=EXP_S, readout_axis="rows", imu=imu, truth=truth, width=W, height=H,
        camera={"fx": F_PX, "fy": F_PX, "cx": CX, "cy": CY},
        leds=[{"id": i, "diameter_m": None} for i in led_map],
        led_positions=lambda: led_map, frame_times=lambda: (t[:n], "frame index / fps"),
    )  # fmt: skip
    return rec, DecodeResult(frames, [], [], [], {})


def bad_ok(frames, floor_m=0.02, k=5.0):
    """Indices of frames ``ok`` with an error above max(k sigma, floor_m) (sigma: the norm of the
    reported per-axis sigmas)."""
    out = []
    for fr in frames:
        if fr["status"] != "ok" or fr.get("error_m") is None:
            continue
        s = np.linalg.norm(fr["sigma_m"]) if fr.get("sigma_m") else 0.0
        if fr["error_m"] > max(k * s, floor_m):
            out.append(fr["index"])
    return out


def run_one(layout, seed, speed, degrees=True, n=20):
    from occjax.locate import locate_recording

    rec, dec = synthetic_recording(layout, n, seed, speed, degrees=degrees)
    res = locate_recording(rec, decoded=dec, per_frame=True)
    st = [fr["status"] for fr in res.frames]
    bad = bad_ok(res.frames)
    errs = [fr["error_m"] for fr in res.frames if fr["status"] == "ok" and fr.get("error_m") is not None]
    return {
        "layout": list(layout),
        "seed": seed,
        "speed_mps": speed,
        "imu": "degrees" if degrees else "radians",
        "frames": len(st),
        "ok": st.count("ok"),
        "unverified": st.count("unverified"),
        "inconsistent": st.count("inconsistent"),
        "other": len(st) - st.count("ok") - st.count("unverified") - st.count("inconsistent"),
        "bad_ok": bad,
        "bad_ok_err_m": [round(fr["error_m"], 4) for fr in res.frames if fr["index"] in bad],
        "ok_err_max_m": max(errs) if errs else None,
    }


NEW_REASONS = (
    "motion untested: the velocities",
    "motion untested: its rolling-shutter motion is the velocity",
    "motion untested: its rolling-shutter motion comes from one",
    "motion untested: the neighbouring fixes' velocities",
)
"""Status reasons of :func:`occjax.per_frame_motion.motion_tested` (every such frame was ``ok`` before it)."""


def walks():
    """Cost on clean walks: per-frame statuses with and without the motion test, same run."""
    sys.path.insert(0, str(ROOT / "scripts"))
    import model_check_faults as mcf

    from occjax.locate import locate_recording

    out = []
    for name, frames, seed, per_frame in (
        ("paper-walk", 120, 31, True), ("paper-walk-1mps", 80, 37, True),
        ("paper-table3", 36, 2019, True), ("paper-table3", 36, 2019, False),
    ):  # fmt: skip
        rec = mcf.recording(name, frames, seed)
        dec = mcf.decoded(rec, name, frames, seed)
        t0 = time.perf_counter()
        res = locate_recording(rec, decoded=dec, per_frame=per_frame)
        rows = mcf.frame_rows(res, rec)
        new = {
            f["index"]
            for f in res.frames
            if f["status"] == "unverified" and (f["status_reason"] or "").startswith(NEW_REASONS)
        }
        before = [dict(r, status="ok") if r["frame"] in new else r for r in rows]
        a, b = mcf.summarise(rows), mcf.summarise(before)
        r = {
            "scenario": name, "per_frame": per_frame, "fixes": a["n_frames"], "seconds": time.perf_counter() - t0,
            "newly_unverified": sorted(new), "after": a, "without_motion_test": b,
        }  # fmt: skip
        out.append(r)
        unv = lambda s: s["status_counts"].get("unverified", 0)
        cm = lambda x: "-" if x is None else f"{100 * x:.2f}"
        print(
            f"| {name} | {'per frame' if per_frame else 'default'} | {a['n_frames']} | "
            f"{unv(b)} -> {unv(a)} | {b['status_counts'].get('ok', 0)} -> {a['status_counts'].get('ok', 0)} | "
            f"{cm(b['ok_error_median_m'])} / {cm(b['ok_error_max_m'])} -> {cm(a['ok_error_median_m'])} / "
            f"{cm(a['ok_error_max_m'])} | {b['bad_ok']} -> {a['bad_ok']} |",
            flush=True,
        )
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="one seed")
    ap.add_argument("--radians", action="store_true", help="the IMU in radians (the clean cost)")
    ap.add_argument("--walks", action="store_true", help="the cost on the clean paper-walk renders")
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args(argv)
    if a.walks:
        print("| scenario | path | fixes | unverified | ok | ok error median / max (cm) | ok > max(5 sigma, 2 cm) |")
        print("|---|---|---|---|---|---|---|")
        res = walks()
        out = a.out or OUT.with_name(OUT.stem + "_walks.json")
        out.write_text(json.dumps(res, indent=1, default=float))
        print(f"wrote {out}")
        return
    seeds = SEEDS[:1] if a.quick else SEEDS
    rows, t0 = [], time.perf_counter()
    print("| layout | seed | speed m/s | IMU | frames | ok | unverified | inconsistent | ok > max(5 sigma, 2 cm) (m) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for layout in LAYOUTS:
        for speed in SPEEDS:
            for seed in seeds:
                r = run_one(layout, seed, speed, degrees=not a.radians)
                rows.append(r)
                bad = ", ".join(f"{e:.2f}" for e in r["bad_ok_err_m"]) or "0"
                print(
                    f"| {r['layout']} | {seed} | {speed} | {r['imu']} | {r['frames']} | {r['ok']} | "
                    f"{r['unverified']} | {r['inconsistent']} | {len(r['bad_ok'])}: {bad} |",
                    flush=True,
                )
    n_bad = sum(1 for r in rows if r["bad_ok"])
    summary = {
        "configurations": len(rows),
        "with_bad_ok": n_bad,
        "bad_ok_frames": sum(len(r["bad_ok"]) for r in rows),
        "ok": sum(r["ok"] for r in rows),
        "unverified": sum(r["unverified"] for r in rows),
        "frames": sum(r["frames"] for r in rows),
        "wall_s": time.perf_counter() - t0,
    }
    print(f"\n{n_bad} of {len(rows)} configurations with a frame ok far off; {summary}")
    out = a.out or (OUT if not a.quick else OUT.with_name(OUT.stem + ("_radians" if a.radians else "") + "_quick.json"))
    if a.radians and a.out is None and not a.quick:
        out = OUT.with_name(OUT.stem + "_radians.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"summary": summary, "rows": rows}, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()

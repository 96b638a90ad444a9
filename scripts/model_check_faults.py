"""Fault table of the model check (issue 12): faults injected into simulated recordings, the share
of frames flagged or repaired, and the error of the frames still ``ok``.

For each scenario (rendered once into benchmarks/data/model_check/, decoded once) and each fault,
``locate_recording`` runs on the faulty map / IMU / intrinsics / decoded output. A frame is
*flagged* when its status is not ``ok`` although it has a fix (inconsistent, untestable,
unverified), or is ``ambiguous`` (two hypotheses far apart explain it: no position), *repaired*
when it is ``ok`` with rejected LEDs or priors. Acceptance: no ``ok`` frame
with an error above max(5 sigma, 2 cm) (``bad_ok``), clean data ``ok``.

    python scripts/model_check_faults.py                 # all scenarios, JSON + markdown table
    python scripts/model_check_faults.py --quick         # the shipped default recording only
    python scripts/model_check_faults.py --per-frame     # every frame solved on its own (locate --per-frame)
    python scripts/model_check_faults.py --scenario calibration --max-frames 60 --update   # one row set, merged

Renders are cached in benchmarks/data/model_check/, decodes there too (keyed by a hash of the
decoder's source, so a decoder change decodes again).

Writes docs/results/model_check_faults.json and prints the table of docs/model-check.md.
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # this checkout's occjax, not an installed one
DATA = ROOT / "benchmarks" / "data" / "model_check"
OUT = ROOT / "docs" / "results" / "model_check_faults.json"

# (scenario, frames, seed); paper-table3 36/2019 is datasets/default
SCENARIOS = [
    ("paper-table3", 36, 2019),
    ("paper-walk", 120, 31),
    ("paper-walk-1mps", 80, 37),  # 1 m/s rms walk, 30 ms read-out (scripts/recording_model_data.py)
    ("calibration", 150, 32),
    ("phone-1080p", 60, 33),
    ("tone", 60, 34),
    # independent renders: 12 MP portrait colour JPEG, read-out along columns (15 us), glare, lens
    # distortion, real specular reflections of the LEDs (docs/simulator.md)
    ("phone-photo-2fsook", 20, 35),
    ("phone-photo-tone", 12, 36),
    # another camera (scripts/recording_model_data.py independent()): 1280x720, f 1100 px, 20 us/row,
    # JPEG q=92, barrel distortion, 5 OCC LEDs 2.2 m above, hand-held sway
    ("independent-720p", 60, 38),
]
NO_DATA = ("too_few_leds", "too_few_anchors", "degenerate_geometry")  # no fix tried: not a row
SOLVE_FAILED = ("not_converged", "nonfinite", "ill_conditioned", "behind_camera")  # flagged, no position
MIRROR_OFFSET_M = 0.25  # the reflecting wall is this far beside the LED: its image is 2x this away


def recording(name, frames, seed):
    from occjax.io import read_recording

    if (name, frames, seed) == ("paper-table3", 36, 2019):
        return read_recording(ROOT / "datasets" / "default")
    path = DATA / f"{name}-{frames}-{seed}"
    if not (path / "meta.json").is_file():
        from occjax.sim.scenarios import get_scenario
        from occjax.sim.simulation import Simulation

        if name in ("paper-walk-1mps", "independent-720p"):
            sys.path.insert(0, str(ROOT / "scripts"))
            from recording_model_data import independent, walk_1mps

            scenario = walk_1mps() if name == "paper-walk-1mps" else independent()
        else:
            scenario = get_scenario(name)
        t0 = time.perf_counter()
        Simulation(scenario, frames, seed).write(path, overwrite=True)
        print(f"rendered {path.name} in {time.perf_counter() - t0:.0f} s", flush=True)
    return read_recording(path)


def _decoder_hash():
    import hashlib

    h = hashlib.sha256()
    files = sorted((ROOT / "occjax").glob("decode/**/*.py")) + sorted((ROOT / "occjax").glob("modulation/**/*.py"))
    for f in files + [ROOT / "occjax" / "protocol.py", ROOT / "occjax" / "io.py"]:
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def decoded(rec, name, frames, seed, max_frames=None):
    """decode_recording(rec, max_frames=max_frames) (the first max_frames frames, as
    ``locate --max-frames``), cached under DATA by scenario, frame limit and decoder source hash."""
    import pickle

    from occjax.decode import decode_recording

    first = f"-first{max_frames}" if max_frames else ""
    path = DATA / f"decoded-{name}-{frames}-{seed}{first}-{_decoder_hash()}.pkl"
    if path.is_file():
        return pickle.loads(path.read_bytes())
    dec = decode_recording(rec, max_frames=max_frames)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(pickle.dumps(dec))
    return dec


def _seen(dec):
    """Map IDs by how many frames decoded them, most first; and the most common pair in a frame."""
    count, pairs = {}, {}
    for fr in dec.frames:
        ids = sorted({d["id"] for d in fr["leds"] if d.get("id") is not None})
        for i in ids:
            count[i] = count.get(i, 0) + 1
        for a in ids:
            for b in ids:
                if a < b:
                    pairs[(a, b)] = pairs.get((a, b), 0) + 1
    order = sorted(count, key=lambda i: -count[i])
    return order, max(pairs, key=pairs.get) if pairs else None


def _diagonal(rec, dec):
    """The two map IDs farthest apart among the pairs seen together in at least half as many frames
    as the most common pair (in a 2 x 2 layout: a diagonal); None without a pair."""
    pairs = {}
    for fr in dec.frames:
        ids = sorted({d["id"] for d in fr["leds"] if d.get("id") is not None})
        for k, a in enumerate(ids):
            for b in ids[k + 1 :]:
                pairs[(a, b)] = pairs.get((a, b), 0) + 1
    if not pairs:
        return None
    top = max(pairs.values())
    pos = lambda i: np.asarray(_led(rec, i)["position_m"], float)
    common = [p for p, n in pairs.items() if 2 * n >= top]
    return max(common, key=lambda p: float(np.linalg.norm(pos(p[0]) - pos(p[1]))))


def _led(rec, i):
    return next(led for led in rec.leds if led["id"] == i)


def _truth_poses(rec):
    from occjax.geometry.rotation import pose_from_attitude

    t = rec.truth
    rv, tv = pose_from_attitude(
        np.stack([t["x_m"], t["y_m"], t["z_m"]], -1),
        np.asarray(t["roll_rad"]),
        np.asarray(t["pitch_rad"]),
        np.asarray(t["yaw_rad"]),
    )
    return {int(f): (np.asarray(r), np.asarray(v)) for f, r, v in zip(t["frame"], rv, tv, strict=True)}


def faults(rec, dec):
    """name -> (recording, decoded, locate kwargs)."""
    order, pair = _seen(dec)
    target = order[0]
    out = {"clean": (rec, dec, {})}
    if pair:
        r = copy.deepcopy(rec)
        a, b = _led(r, pair[0]), _led(r, pair[1])
        a["position_m"], b["position_m"] = b["position_m"], a["position_m"]
        out["two IDs swapped in the map"] = (r, dec, {})
    diag = _diagonal(rec, dec)
    if diag:
        r = copy.deepcopy(rec)
        a, b = _led(r, diag[0]), _led(r, diag[1])
        a["position_m"], b["position_m"] = b["position_m"], a["position_m"]
        out["diagonal swap in the map"] = (r, dec, {})
    for off in (0.1, 0.3, 1.0):
        r = copy.deepcopy(rec)
        _led(r, target)["position_m"] = np.asarray(_led(r, target)["position_m"], float) + [off, 0.0, 0.0]
        out[f"one LED {off:g} m off"] = (r, dec, {})
    fx = rec.camera["fx"]
    out["focal 3x"] = (rec, dec, {"focal_px": 3 * fx})
    out["focal 1e6"] = (rec, dec, {"focal_px": 1e6})
    r = copy.deepcopy(rec)
    r.camera = {k: v for k, v in r.camera.items() if k not in ("fx", "fy")}
    out["focal 3x, no camera.fx"] = (r, dec, {"focal_px": 3 * fx})
    out["focal 1e6, no camera.fx"] = (r, dec, {"focal_px": 1e6})
    if rec.imu is not None:
        r = copy.deepcopy(rec)
        for col in ("roll_rad", "pitch_rad"):
            r.imu[col] = np.rad2deg(r.imu[col])
        out["IMU in degrees"] = (r, dec, {})
    if rec.truth is not None and "roll_rad" in rec.truth.dtype.names:
        out["reflection decoded as its source"] = (rec, _reflected(rec, dec, target), {})
    if len(order) > 1:
        out["wrong ID (its owner not decoded)"] = (rec, _wrong_id(dec, order[0], order[1]), {})
    return out


def _reflected(rec, dec, target):
    """The region with ID ``target`` is its mirror image in a wall MIRROR_OFFSET_M beside the LED."""
    from occjax.geometry.camera import distortion_from_coefficients, pinhole, project

    poses = _truth_poses(rec)
    L = np.asarray(_led(rec, target)["position_m"], float) + [2 * MIRROR_OFFSET_M, 0.0, 0.0]
    cam = rec.camera
    lens = distortion_from_coefficients([cam.get(k) or 0.0 for k in ("k1", "k2", "p1", "p2", "k3")])
    camera = pinhole(cam["fx"], cam["cx"], cam["cy"], fy=cam.get("fy"), distortion=lens)
    out = copy.deepcopy(dec)
    for fr in out.frames:
        if fr["index"] not in poses:
            continue
        rv, tv = poses[fr["index"]]
        uv = np.asarray(project(L[None], rv, tv, camera))[0]
        inside = 0 <= uv[0] < rec.width and 0 <= uv[1] < rec.height
        for d in fr["leds"]:
            if d.get("id") == target and inside:
                d["center_px"] = uv.tolist()
    return out


def _wrong_id(dec, victim, owner):
    """LED ``victim`` decoded as ``owner``, whose own region is not decoded (lost, occluded)."""
    out = copy.deepcopy(dec)
    for fr in out.frames:
        fr["leds"] = [d for d in fr["leds"] if d.get("id") != owner]
        for d in fr["leds"]:
            if d.get("id") == victim:
                d["id"] = owner
    return out


def frame_rows(res, rec):
    truth = {}
    if rec.truth is not None:
        t = rec.truth
        truth = {
            int(f): np.array([x, y, z]) for f, x, y, z in zip(t["frame"], t["x_m"], t["y_m"], t["z_m"], strict=True)
        }
    rows = []
    for f in res.frames:
        # a frame without a position is flagged when the solve gave a verdict on it (`ambiguous`: two
        # hypotheses explain it; a failed solve: ill conditioned, not converged, behind the camera),
        # left out when it had too few LEDs to solve (NO_DATA)
        if f["position_m"] is None and f["status"] in NO_DATA:
            continue
        has = f["position_m"] is not None and f["index"] in truth
        err = float(np.linalg.norm(np.array(f["position_m"]) - truth[f["index"]])) if has else None
        sig = float(np.linalg.norm(f["sigma_m"])) if f["sigma_m"] else None
        rows.append(
            {
                "frame": f["index"],
                "status": f["status"],
                "error_m": err,
                "sigma_m": sig,
                "repaired": bool(f["rejected_leds"] or f["rejected_priors"]),
                "p_value": f["p_value"],
            }
        )
    return rows


def summarise(rows):
    n = len(rows)
    ok = [r for r in rows if r["status"] == "ok"]
    err = np.array([r["error_m"] for r in ok if r["error_m"] is not None])
    bound = [max(5 * (r["sigma_m"] or 0.0), 0.02) for r in ok if r["error_m"] is not None]
    bad = int(np.sum(err > np.array(bound))) if err.size else 0
    counts = {}
    for r in rows:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    return {
        "n_frames": n,
        "status_counts": counts,
        "flagged": (n - len(ok)) / n if n else None,
        "repaired": sum(r["repaired"] for r in ok) / n if n else None,
        "ok_unrepaired": sum(not r["repaired"] for r in ok) / n if n else None,
        "ok_error_median_m": float(np.median(err)) if err.size else None,
        "ok_error_max_m": float(np.max(err)) if err.size else None,
        "bad_ok": bad,
    }


def run(scenarios, per_frame=False, only=None, max_frames=None, on_row=None):
    """Rows of the table for ``scenarios`` x faults (``only``: these faults); ``max_frames``: only
    each recording's first frames (decoded and located), recorded in the row; ``on_row(row)`` is
    called after each row (the JSON is written as the rows come, so an interrupted run keeps them)."""
    from occjax.locate import locate_recording

    results = []
    for name, frames, seed in scenarios:
        rec = recording(name, frames, seed)
        t0 = time.perf_counter()
        limit = max_frames if max_frames and max_frames < frames else None
        dec = decoded(rec, name, frames, seed, limit)
        print(f"{name}: decoded {len(dec.frames)} frames in {time.perf_counter() - t0:.1f} s", flush=True)
        for fault, (r, d, kw) in faults(rec, dec).items():
            if only and fault not in only:
                continue
            t0 = time.perf_counter()
            res = locate_recording(r, decoded=d, per_frame=per_frame, **kw)
            s = summarise(frame_rows(res, rec))
            s.update(scenario=name, fault=fault, seconds=time.perf_counter() - t0, first_frames=limit)
            results.append(s)
            print(json.dumps(s), flush=True)
            if on_row:
                on_row(s)
    return results


def table(results) -> str:
    pct = lambda x: "-" if x is None else f"{100 * x:.0f} %"
    cm = lambda x: "-" if x is None else f"{100 * x:.2f}"
    lines = [
        "| scenario | fault | frames | flagged | of which unverified | of which ambiguous | of which no fix "
        "| repaired | ok as is | ok error median / max (cm) | ok > max(5 sigma, 2 cm) | run at |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for s in results:
        share = lambda sts, s=s: (
            sum(s["status_counts"].get(st, 0) for st in sts) / s["n_frames"] if s["n_frames"] else None
        )
        unv, amb, nofix = share(["unverified"]), share(["ambiguous"]), share(SOLVE_FAILED)
        first = f" (first {s['first_frames']})" if s.get("first_frames") else ""
        lines.append(
            f"| {s['scenario']}{first} | {s['fault']} | {s['n_frames']} | {pct(s['flagged'])} | {pct(unv)} | {pct(amb)} | {pct(nofix)} | {pct(s['repaired'])} | "
            f"{pct(s['ok_unrepaired'])} | {cm(s['ok_error_median_m'])} / {cm(s['ok_error_max_m'])} | {s['bad_ok']} | "
            f"{s.get('commit') or '-'} |"
        )
    return "\n".join(lines)


def merged(doc, results, commit) -> dict:
    """``doc`` (a stored JSON) with ``results`` in place of its rows of the same scenario x fault,
    rows ordered as SCENARIOS and the fault list; ``commit`` names the newest run."""
    new = {(r["scenario"], r["fault"]): r for r in results}
    rows = {(r["scenario"], r["fault"]): r for r in doc.get("results", [])}
    rows.update(new)
    order = {name: k for k, (name, _, _) in enumerate(SCENARIOS)}
    faults_order = [
        "clean", "two IDs swapped in the map", "diagonal swap in the map", "one LED 0.1 m off", "one LED 0.3 m off", "one LED 1 m off",
        "focal 3x", "focal 1e6", "focal 3x, no camera.fx", "focal 1e6, no camera.fx", "IMU in degrees",
        "reflection decoded as its source", "wrong ID (its owner not decoded)",
    ]  # fmt: skip
    rank = lambda key: (order.get(key[0], len(order)), faults_order.index(key[1]) if key[1] in faults_order else 99)
    scen = {tuple(s) for s in doc.get("scenarios", [])} | {tuple(s) for s in SCENARIOS if s[0] in {k[0] for k in new}}
    commits = sorted({r.get("commit") or doc.get("commit") or "?" for r in rows.values()})
    return {
        "commit": commit,
        "commits": commits,
        "per_frame": doc.get("per_frame"),
        "scenarios": [list(s) for s in sorted(scen, key=lambda s: order.get(s[0], 99))],
        "results": [rows[k] for k in sorted(rows, key=rank)],
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the shipped default recording only")
    ap.add_argument("--scenario", action="append", help="only these scenario names")
    ap.add_argument("--fault", action="append", help="only these faults (names as in the table)")
    ap.add_argument("--per-frame", action="store_true", help="solve every frame on its own (locate --per-frame)")
    ap.add_argument("--out", default=None, help="JSON path (default docs/results/model_check_faults[_per_frame].json)")
    ap.add_argument(
        "--max-frames", type=int, default=None, help="only the first N frames of each recording (the row says so)"
    )
    ap.add_argument("--table", action="store_true", help="print the table of the stored results and exit")
    ap.add_argument(
        "--update",
        action="store_true",
        help="merge the rows run now into the stored JSON (replacing the same scenario x fault; each row names its commit)",
    )
    args = ap.parse_args()
    if args.out is None:
        args.out = str(OUT.with_name(OUT.stem + "_per_frame.json") if args.per_frame else OUT)
    if args.table:
        print(table(json.loads(Path(args.out).read_text())["results"]))
        return
    sc = SCENARIOS[:1] if args.quick else [s for s in SCENARIOS if not args.scenario or s[0] in args.scenario]
    import subprocess

    commit = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=ROOT
    ).stdout.strip()
    if args.max_frames is not None and args.max_frames < 1:
        ap.error(f"--max-frames: must be >= 1, got {args.max_frames}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    stored = json.loads(out.read_text()) if args.update and out.is_file() else None
    done = []

    def write(row):
        row["commit"] = commit
        done.append(row)
        doc = {"commit": commit, "per_frame": args.per_frame, "scenarios": sc, "results": done}
        if stored is not None:
            doc = merged(stored, done, commit)
        out.write_text(json.dumps(doc, indent=1) + "\n")

    run(sc, args.per_frame, args.fault, args.max_frames, on_row=write)
    print(table(json.loads(out.read_text())["results"]) if done else "no rows")


if __name__ == "__main__":
    main()

"""Coverage of the recording model's 95 % intervals per scenario, same run: before / after the
bounded pixel variance factor, and with the decoder's ellipticity correction (issue 14 item 4).

    python scripts/recording_model_data.py --out DATA                 # renders (once)
    python scripts/recording_coverage_ab.py --data DATA --work WORK [--only NAME ...]

Each scenario's frames are decoded twice (WORK/ell0/NAME, WORK/ell1/NAME: links to DATA's
recording + a decoded.json with ``ELLIPTICITY_CORRECTION`` off / on). Variants: "before" (off,
the pixel factor applied as estimated, below 1 too, as main did before), "after" (as shipped:
off, the bounded factor ``applied_pixel_variance``), "after+ell" (the correction on), "exact" (the shipped decode with every
matched centre replaced by its true rim-ellipse centre plus a draw of N(0, its center_cov_px2):
the decoder's covariance exactly right, so what is left is the recording model's). Then
``locate_recording`` (the recording model, imu.csv as simulated, the study's evaluation:
``recording_model_study.evaluate``) on each recording's first ``FRAMES`` frames. Reported per
variant: ok frames, median error, per-axis coverage with its binomial 95 % half-width, median
|z| (0.674 for a normal), the pixel factor (estimated, applied, standard error) and the motion
model. Writes docs/results/recording_coverage_ab.json and docs/figures/recording_coverage_ab.png.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

from recording_model_study import evaluate  # noqa: E402

FRAMES = {  # scenario -> frames solved (None: all)
    "paper-table3": None,
    "paper-walk": None,
    "paper-walk-1mps": 100,
    "calibration": 120,
    "phone-photo-2fsook": None,
    "phone-1080p": None,
    "independent-720p": None,
}


VARIANTS = ("before", "after", "after+ell", "exact")
DECODE = {"before": "ell0", "after": "ell0", "after+ell": "ell1", "exact": "exact"}


def variant(name: str):
    """Context: the decoder / recording-model switches of a variant."""
    import contextlib

    import occjax.geometry.recording as recording
    from occjax.decode import covariance

    @contextlib.contextmanager
    def ctx():
        saved = covariance.ELLIPTICITY_CORRECTION, recording.applied_pixel_variance
        covariance.ELLIPTICITY_CORRECTION = name == "after+ell"
        if name == "before":
            recording.applied_pixel_variance = lambda s2, redundancy, *a: float(s2)
        try:
            yield
        finally:
            covariance.ELLIPTICITY_CORRECTION, recording.applied_pixel_variance = saved

    return ctx()


def prepare(data: Path, work: Path, name: str, var: str) -> Path:
    """WORK/VAR/NAME: links to DATA/NAME's files, and its decode under the variant."""
    from occjax.decode import decode_recording
    from occjax.io import read_recording

    if var == "exact":
        return exact(prepare(data, work, name, "after"), work / "exact" / name)
    out = work / DECODE[var] / name
    out.mkdir(parents=True, exist_ok=True)
    for f in (data / name).iterdir():
        if f.name != "decoded.json" and not (out / f.name).exists():
            (out / f.name).symlink_to(f.resolve())
    if not (out / "decoded.json").is_file():
        t0 = time.perf_counter()
        with variant(var), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            dec = decode_recording(read_recording(out))
        (out / "decoded.json").write_text(dec.to_json())
        print(f"{name} {var}: decoded in {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    return out


def exact(src: Path, out: Path, seed: int = 1) -> Path:
    """OUT: SRC's recording with every decoded LED that matches a truth LED moved to its true
    rim-ellipse centre plus a draw of N(0, its center_cov_px2): centres whose errors are exactly
    what the decoder's covariance says, so the recording model alone decides the coverage."""
    from centre_radial_bias import MATCH_PX, matched_truth

    out.mkdir(parents=True, exist_ok=True)
    for f in src.iterdir():
        if f.name != "decoded.json" and not (out / f.name).exists():
            (out / f.name).symlink_to(f.resolve())
    if not (out / "decoded.json").is_file():
        dec = json.loads((src / "decoded.json").read_text())
        truth = np.genfromtxt(src / "truth_leds.csv", delimiter=",", names=True, dtype=None, encoding="utf-8")
        rng = np.random.default_rng(seed)
        for fr in dec["frames"]:
            for o, xy in matched_truth(type("One", (), {"frames": [fr]})(), truth, MATCH_PX):
                o["center_px"] = (xy + rng.multivariate_normal(np.zeros(2), np.asarray(o["center_cov_px2"]))).tolist()
        (out / "decoded.json").write_text(json.dumps(dec))
    return out


def solve(path: Path, var: str, frames) -> dict:
    from recording_model_data import load_decoded

    from occjax.io import read_recording
    from occjax.locate import locate_recording

    rec, dec = read_recording(path), load_decoded(path)
    if frames:
        dec.frames = dec.frames[:frames]
    with variant(var), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = locate_recording(rec, decoded=dec)
    out = evaluate(res, rec)
    n = out["n_ok"]
    if n:
        c = np.array(out["coverage95"])
        out["coverage95_halfwidth"] = (1.96 * np.sqrt(np.maximum(c * (1 - c), 0.05 * 0.95) / n)).round(3).tolist()
    r = res.recording or {}
    out["recording"] = {k: r.get(k) for k in ("motion", "pixel_factor", "pixel_factor_se", "pixel_factor_applied")}
    out["frames_solved"] = len(dec.frames)
    return out


def figure(results: dict, path: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [n for n in FRAMES if n in results]
    fig, ax = plt.subplots(figsize=(9, 4))
    x = np.arange(len(names))
    for k, (var, c) in enumerate(
        (("before", "tab:gray"), ("after", "tab:blue"), ("after+ell", "tab:orange"), ("exact", "tab:green"))
    ):
        cov = np.array([results[n].get(var, {}).get("coverage95") or [np.nan] * 3 for n in names], float)
        hw = np.array([results[n].get(var, {}).get("coverage95_halfwidth") or [np.nan] * 3 for n in names], float)
        for j, mk in enumerate("o^s"):
            ax.errorbar(
                x + (k - 1.5) * 0.22 + (j - 1) * 0.06, cov[:, j], yerr=hw[:, j], fmt=mk, color=c, ms=4, lw=0.8,
                label=f"{var}" if j == 0 else None,
            )  # fmt: skip
    ax.axhspan(0.92, 0.97, color="0.85", zorder=0, label="target [0.92, 0.97]")
    ax.axhline(0.95, color="0.5", lw=0.8)
    ax.set_xticks(
        x, [f"{n}\n({results[n].get('after', {}).get('n_ok')} ok)" for n in names], rotation=20, ha="right", fontsize=8
    )
    ax.set_ylabel("coverage of the 95 % interval (x o, y ^, z s)")
    ax.set_ylim(0.5, 1.02)
    ax.legend(loc="lower left", fontsize=8)
    ax.set_title("Recording model: per-axis coverage (binomial 95 % bars), imu.csv as simulated, same decodes")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--work", type=Path, required=True)
    ap.add_argument("--only", nargs="*", default=None)
    ap.add_argument("--redo", action="store_true", help="solve again the variants already in --out")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "results" / "recording_coverage_ab.json")
    a = ap.parse_args(argv)
    results = json.loads(a.out.read_text()) if a.out.is_file() else {}
    for name, frames in FRAMES.items():
        if a.only and name not in a.only:
            continue
        row = {}
        for var in VARIANTS:
            if var in row or var in results.get(name, {}) and not a.redo:
                row[var] = results[name][var]
                continue
            row[var] = solve(prepare(a.data, a.work, name, var), var, frames)
            s = row[var]
            print(
                f"{name:20s} {var:6s} ok {s['n_ok']}/{s['frames_solved']} median {s.get('median_error_mm', np.nan):.2f} mm "
                f"cov {s.get('coverage95')} +- {s.get('coverage95_halfwidth')} |z| {s.get('median_abs_z')} {s['recording']}",
                flush=True,
            )
        results[name] = row
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps(results, indent=1))
    figure(results, ROOT / "docs" / "figures" / "recording_coverage_ab.png")


if __name__ == "__main__":
    main()

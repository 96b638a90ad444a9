"""Reliability of the tone-ID confidence from ``scripts/decode_tone_short_study.py`` results:
per confidence bin the labels (every region's best option in its frame's assignment, reported
or not), their wrong count, the expected wrong count (sum of 1 - confidence) and the right-rate
with its binomial 95 % interval (Clopper-Pearson); a reliability figure, before / after.

Usage: python scripts/decode_tone_reliability.py LABEL=before.json,after.json [...]
       [--fig docs/figures/decode_tone_reliability.png] [--out benchmarks/results/decode_tone_reliability.json]
(each argument: a seed's label and its two study JSONs, the same renders decoded by two checkouts)
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from scipy.stats import beta

EDGES = (0.5, 0.7, 0.9, 0.99, 0.999, 1.0 + 1e-12)


def labels(path):
    """(confidence, wrong) of every labelled LED and the reported right / wrong / unassigned counts."""
    res = json.loads(Path(path).read_text())
    rows = [x for per in res["cases"].values() for v in per.values() for x in v["leds"]]
    rows += [x for v in res.get("sim", {}).values() for x in v["leds"]]
    g = [x for x in rows if x.get("label") is not None and x.get("confidence") is not None]
    conf = np.array([x["confidence"] for x in g], np.float64)
    bad = np.array([x["label"] != x["true"] for x in g], bool)
    right = sum(1 for x in rows if x["id"] is not None and x["id"] == x["true"])
    wrong = sum(1 for x in rows if x["id"] is not None and x["id"] != x["true"])
    return conf, bad, {"right": right, "wrong": wrong, "unassigned": len(rows) - right - wrong}


def bins(conf, bad):
    out = []
    for lo, hi in zip(EDGES[:-1], EDGES[1:], strict=True):
        m = (conf >= lo) & (conf < hi)
        n, w = int(m.sum()), int(bad[m].sum())
        r = n - w
        ci = (
            float(beta.ppf(0.025, r, w + 1)) if r > 0 else 0.0,
            float(beta.ppf(0.975, r + 1, w)) if w > 0 else 1.0,
        )
        out.append({"from": lo, "to": min(hi, 1.0), "n": n, "wrong": w, "expected_wrong": float((1 - conf[m]).sum()),
                    "mean_confidence": float(conf[m].mean()) if n else None,
                    "right_rate": r / n if n else None, "right_ci95": ci,
                    "ok": bool(n == 0 or ci[1] >= lo), "underconfident": bool(n > 0 and ci[0] > min(hi, 1.0))})  # fmt: skip
    at99 = conf >= 0.99
    return out, {"n": int(at99.sum()), "wrong": int(bad[at99].sum())}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", help="LABEL=before.json,after.json (LABEL: the panel's title)")
    ap.add_argument("--fig", default="docs/figures/decode_tone_reliability.png")
    ap.add_argument("--out", default="benchmarks/results/decode_tone_reliability.json")
    ap.add_argument("--names", default="before,after", help="legend names of the two checkouts")
    args = ap.parse_args()
    names = args.names.split(",")
    result = {}
    for run in args.runs:
        label, files = run.split("=")
        result[label] = {}
        for name, f in zip(("before", "after"), files.split(","), strict=True):
            conf, bad, counts = labels(f)
            b, at99 = bins(conf, bad)
            result[label][name] = {"file": f, **counts, "at_least_0.99": at99, "bins": b}
            print(f"{label} {name:6s} right/wrong/unassigned {counts['right']}/{counts['wrong']}/{counts['unassigned']}"
                  f"  wrong at >= 0.99: {at99['wrong']} / {at99['n']}")  # fmt: skip
            for x in b:
                ci = x["right_ci95"]
                print(f"    [{x['from']}, {x['to']:.3f}): n {x['n']:4d} wrong {x['wrong']:3d} expected "
                      f"{x['expected_wrong']:6.1f}  right {x['right_rate'] if x['n'] else float('nan'):.3f} "
                      f"[{ci[0]:.3f}, {ci[1]:.3f}] {'OVERCONFIDENT' if not x['ok'] else 'underconfident' if x['underconfident'] else 'ok'}")  # fmt: skip
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=1))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(result), figsize=(4.2 * len(result), 4), squeeze=False)
    for ax, (label, r) in zip(axes[0], result.items(), strict=True):
        lo = np.array(EDGES[:-1])
        xs = np.arange(len(lo))
        for k, (name, style) in enumerate((("before", "s--"), ("after", "o-"))):
            b = r[name]["bins"]
            rate = np.array([x["right_rate"] if x["n"] else np.nan for x in b])
            err = np.array([[x["right_rate"] - x["right_ci95"][0], x["right_ci95"][1] - x["right_rate"]]
                            if x["n"] else [np.nan, np.nan] for x in b]).T  # fmt: skip
            conf = np.array([x["mean_confidence"] if x["n"] else np.nan for x in b])
            ax.errorbar(xs + (k - 0.5) * 0.15, rate, yerr=err, fmt=style, capsize=3,
                        label=f"{names[k]}: {r[name]['right']} IDs right, {r[name]['at_least_0.99']['wrong']} wrong")  # fmt: skip
            ax.plot(xs + (k - 0.5) * 0.15, conf, "k_", ms=10)
        for i, x in enumerate(lo):
            ax.add_patch(plt.Rectangle((i - 0.4, x), 0.8, min(EDGES[i + 1], 1.0) - x, color="0.85", zorder=0))
        ax.set_xticks(xs, [f"[{a:g}, {min(b, 1):g})" for a, b in zip(EDGES[:-1], EDGES[1:], strict=True)], fontsize=7)
        ax.set_ylim(0.4, 1.01)
        ax.set_title(label, fontsize=9)
        ax.set_xlabel("confidence bin (grey: where the right-rate should lie; -: mean confidence)", fontsize=7)
        ax.set_ylabel("right-rate (95 % interval)")
        ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    Path(args.fig).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.fig, dpi=110)
    print("wrote", args.out, args.fig)


if __name__ == "__main__":
    main()

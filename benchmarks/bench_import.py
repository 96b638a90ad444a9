"""Start-up cost: ``import occjax``, ``occjax --help`` and the first touch of an entry point.

Each case runs in a fresh interpreter (``python -c ...``), alternating cases so that load on this
shared machine hits them alike; the median of N runs is reported, and for ``import occjax`` the
ratio to a baseline measured in the same run: ``import jax`` (what ``import occjax`` cost before
its exports became lazy) and a bare interpreter.

    python benchmarks/bench_import.py [N]      -> benchmarks/results/bench_import.json
"""

from __future__ import annotations

import json
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CASES = {
    "python": "pass",
    "import jax": "import jax",
    "import occjax": "import occjax",
    "occjax --help": "import sys; sys.argv=['occjax','--help']; import occjax.cli as c\ntry: c.main()\nexcept SystemExit: pass",
    "occjax.read_recording": "import occjax; occjax.read_recording",
    "occjax.locate_recording": "import occjax; occjax.locate_recording",
}


def run(n: int) -> dict:
    times = {k: [] for k in CASES}
    for _ in range(n):
        for name, code in CASES.items():
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-c", code], cwd=ROOT, check=True, capture_output=True)
            times[name].append(time.perf_counter() - t0)
    med = {k: statistics.median(v) for k, v in times.items()}
    probe = "import sys, occjax; print(sorted(m for m in ('jax', 'cv2', 'numpy', 'scipy') if m in sys.modules))"
    loaded = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, check=True, capture_output=True, text=True)
    return {
        "n_runs": n,
        "median_s": med,
        "import_occjax_over_import_jax": med["import occjax"] / med["import jax"],
        "import_occjax_minus_python_s": med["import occjax"] - med["python"],
        "heavy_modules_after_import_occjax": loaded.stdout.strip(),
        "machine": platform.platform(),
        "load_average": list(__import__("os").getloadavg()),
    }


if __name__ == "__main__":
    res = run(int(sys.argv[1]) if len(sys.argv) > 1 else 5)
    for k, v in res["median_s"].items():
        print(f"{k:26s} {v * 1000:8.0f} ms")
    print(
        f"import occjax / import jax: {res['import_occjax_over_import_jax']:.3f}; "
        f"modules loaded by import occjax: {res['heavy_modules_after_import_occjax']}"
    )
    out = ROOT / "benchmarks" / "results" / "bench_import.json"
    out.write_text(json.dumps(res, indent=1) + "\n")
    print(f"wrote {out}")

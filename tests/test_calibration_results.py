"""calibration/results/: the shipped calibration files load as ``--calibration`` files and agree
with the truth of the renders they came from (calibration/results/truth.json)."""

import json
from pathlib import Path

import pytest

from occjax.calibrate.result import load_calibration

RESULTS = Path(__file__).resolve().parents[1] / "calibration" / "results"
TRUTH = json.loads((RESULTS / "truth.json").read_text())["files"]


@pytest.mark.parametrize("name", sorted(TRUTH))
def test_shipped_calibration_loads_and_covers_its_truth(name):
    truth = TRUTH[name]["truth"]
    cal = load_calibration(RESULTS / name, width=800, height=600)
    assert abs(cal["focal_px"] - truth["focal_px"]) < 3 * cal["sigma_focal_px"]
    if cal.get("row_time_s"):
        assert abs(cal["row_time_s"] - truth["row_time_s"]) < 3 * cal["sigma_row_time_s"]


def test_every_calibration_file_has_its_truth():
    files = {p.name for p in RESULTS.glob("*.json")} - {"truth.json"}
    assert files == set(TRUTH)

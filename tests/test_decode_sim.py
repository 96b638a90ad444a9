"""The decoder on the simulator's paper-table3 renders (occjax.sim, truth only used here)."""

import csv

import numpy as np
import pytest

from occjax.decode import decode_recording
from occjax.io import read_recording

sim = pytest.importorskip("occjax.sim")


@pytest.fixture(scope="module")
def table3(tmp_path_factory):
    s = sim.Simulation("paper-table3", n_frames=36, seed=4, jpeg_quality=70)
    return read_recording(s.write(tmp_path_factory.mktemp("sim") / "pt3"))


def test_paper_table3_ids_and_centres(table3):
    res = decode_recording(table3)
    assert not res.warnings
    with open(table3.extra_path("truth_leds.csv")) as f:
        truth = [
            r for r in csv.DictReader(f) if r["kind"] == "occ" and r["visible"] == "1" and r["cut_by_border"] == "0"
        ]
    tracks = {t["track"]: t for t in res.tracks}
    assert all(t["status"] == "ok" for t in tracks.values())
    frames = {fr["index"]: fr["leds"] for fr in res.frames}
    errs, n_sym, n_wrong = [], 0, 0
    for r in truth:
        u, v = float(r["u_px"]), float(r["v_px"])
        leds = frames[int(r["frame"])]
        d = [np.hypot(o["center_px"][0] - u, o["center_px"][1] - v) for o in leds]
        o = leds[int(np.argmin(d))]
        errs.append(min(d))
        assert o["id"] == int(r["led_id"])  # every LED ID correct
        if r["boundary_in_image"] == "0" and o["symbol"] is not None:
            n_sym += 1
            n_wrong += o["symbol"] != int(r["symbol"])
    assert n_wrong == 0 and n_sym >= 0.9 * len(truth)
    assert np.median(errs) < 0.25 and np.percentile(errs, 95) < 0.6  # paper: 1-6 px

"""The phone-photo scenarios (reduced-resolution copies, same physics), their recordings, and the
shipped calibration scenario through the two CLI steps."""

import json

import numpy as np
import pytest

from occjax.cli import main
from occjax.io import RecordingError, read_recording
from occjax.sim import Simulation
from occjax.sim.scenarios import phone_photo_2fsook, phone_photo_tone

SCALE = 0.25  # 756 x 1008: the same LEDs in subcarrier periods, 1/16 of the pixels


@pytest.fixture(scope="module")
def tone_rec(tmp_path_factory):
    p = tmp_path_factory.mktemp("phone") / "tone"
    sim = Simulation(phone_photo_tone(SCALE), None, seed=4, jpeg_in_render=False)
    sim.write(p)
    return p, sim


def truth_rows(path):
    import csv

    with open(path / "truth_leds.csv", newline="") as f:
        return list(csv.DictReader(f))


def test_phone_tone_recording_holds_what_the_scenario_promises(tone_rec):
    path, sim = tone_rec
    rec = read_recording(path)
    meta = rec.meta
    assert rec.readout_axis == "cols" and rec.scheme == "tone" and rec.n_frames == 6
    assert {d["id"] for d in meta["leds"]} == set(range(1, 7))  # the map: beacons only, no mirror images
    refl = meta["simulation"]["reflections"]
    assert len(refl) == 6 and all(r["mirror"]["reflectance"] == 0.04 for r in refl)
    assert meta["simulation"]["glare"]["fraction"] > 0 and meta["simulation"]["sensor"]["tone_curve"] == "srgb"
    assert {"p1", "p2", "k3"} <= set(meta["camera"]) and rec.camera["k3"] == pytest.approx(0.1)
    rows = truth_rows(path)
    vis = [r for r in rows if r["visible"] == "1"]
    beacons = [r for r in vis if r["kind"] == "tone"]
    mirrored = [r for r in vis if r["kind"] == "reflection"]
    assert len({r["frame"] for r in beacons}) == 6  # every photo shows the rig
    assert mirrored and all(int(r["led_id"]) in range(1, 7) for r in mirrored)  # reflections carry their source's ID
    # the far photos are small: some beacons span less than two 2 kHz periods, the near ones many
    period = {int(d["id"]): 1 / (d["tone_hz"] * rec.row_time_s) for d in meta["leds"]}
    spans = [2 * float(r["semi_major_px"]) / period[int(r["led_id"])] for r in beacons]
    assert min(spans) < 2.0 and max(spans) > 6.0
    img = rec.read_frame(0)
    assert img.dtype == np.uint8 and np.median(img) <= 2  # a dark room


def test_phone_tone_bands_reach_into_the_halo(tone_rec):
    """Around a beacon, the halo beyond the disc is banded: the column profile a few disc radii out
    correlates with the disc's own (the same rows' modulation), as in the real photos."""
    path, sim = tone_rec
    rows = truth_rows(path)
    r = max(
        (r for r in rows if r["kind"] == "tone" and r["visible"] == "1" and r["frame"] == "3"),
        key=lambda r: float(r["semi_major_px"]),
    )
    img, _ = sim.frame(3)
    e = img.astype(float)
    u0, u1 = int(float(r["bbox_u0"])), int(float(r["bbox_u1"]))
    vc, b = float(r["v_px"]), float(r["semi_minor_px"])
    disc_prof = e[int(vc) - 1 : int(vc) + 2, u0:u1].mean(0)
    halo_rows = np.r_[int(vc - b - 10) : int(vc - b - 2), int(vc + b + 2) : int(vc + b + 10)]
    halo_prof = e[halo_rows, u0:u1].mean(0)
    assert halo_prof.mean() > np.median(e) + 0.2  # brighter than the room
    assert np.corrcoef(disc_prof, halo_prof)[0, 1] > 0.6


def test_phone_2fsook_scenario_renders_its_rig():
    sim = Simulation(phone_photo_2fsook(SCALE), 2, seed=1)
    img, truth = sim.frame(0)
    assert img.shape == (1008, 756)
    occ = [t for t in truth if t["kind"] == "occ" and t["visible"]]
    assert len(occ) == 4 and all(t["semi_major_px"] > 20 for t in occ)
    assert sim.meta()["modulation"]["symbol_rate_hz"] == sim.camera.fps == 10.0


def test_reader_takes_the_full_distortion_model(tone_rec, tmp_path):
    path, _ = tone_rec
    meta = json.loads((path / "meta.json").read_text())
    meta["camera"]["p1"] = "0.1"
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(RecordingError, match="camera.p1"):
        read_recording(bad)


def test_tone_calibration_scenario_is_shipped(capsys):
    """(`occjax simulate --scenario tone-calibration` then `occjax calibrate` runs in
    tests/test_calibrate_cli.py::test_focal_end_to_end.)"""
    assert main(["simulate", "--list"]) == 0
    assert "tone-calibration: Calibration set for `occjax calibrate`" in capsys.readouterr().out

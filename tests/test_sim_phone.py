"""The phone-photo scenarios (reduced-resolution copies, same physics), their recordings, and the
shipped calibration scenario through the two CLI steps."""

import json

import cv2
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
    assert img.shape == (1008, 756, 3) and img.dtype == np.uint8 and np.median(img) <= 2  # colour; a dark room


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
    e = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY).astype(float)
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
    assert img.shape == (1008, 756, 3)
    occ = [t for t in truth if t["kind"] == "occ" and t["visible"]]
    assert len(occ) == 4 and all(t["semi_major_px"] > 20 and t["visible_fraction"] == 1 for t in occ)
    mirrored = [t for t in truth if t["kind"] == "reflection" and t["visible"]]
    assert {t["led_id"] for t in mirrored} == {7, 20}  # the two LEDs nearest the glass partition
    assert sim.meta()["modulation"]["symbol_rate_hz"] == sim.camera.fps == 10.0


def jpeg_sampling(data: bytes):
    """Component id -> (h, v) sampling factors, read from the JPEG's baseline frame header (SOF0)."""
    i = data.index(b"\xff\xc0")
    n = data[i + 9]
    return {data[i + 10 + 3 * k]: (data[i + 11 + 3 * k] >> 4, data[i + 11 + 3 * k] & 15) for k in range(n)}


def test_phone_frames_are_colour_jpegs_with_half_resolution_chroma(tone_rec):
    path, sim = tone_rec
    data = (path / "frames" / "000000.jpg").read_bytes()
    sf = jpeg_sampling(data)
    assert sf == {1: (2, 2), 2: (1, 1), 3: (1, 1)}  # Y full, Cb and Cr at half resolution both ways (4:2:0)
    # the stored chroma planes: each 2 x 2 block of the decoded image shares one Cb, Cr sample, so
    # the chroma of the decoded file hardly changes inside a block; luma changes freely
    ycc = cv2.cvtColor(cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2YCrCb).astype(float)
    blocks = ycc[: ycc.shape[0] // 2 * 2, : ycc.shape[1] // 2 * 2].reshape(
        ycc.shape[0] // 2, 2, ycc.shape[1] // 2, 2, 3
    )
    within = blocks.std(axis=(1, 3)).mean(axis=(0, 1))
    assert within[0] > 3 * max(within[1], within[2])


def test_colour_response_white_leds_neutral_and_sources_coloured(tone_rec):
    _, sim = tone_rec
    img, truth = sim.frame(5)  # 8 m: the doorway is in view
    door = truth[6]  # the scenario's tungsten-lit doorway
    assert door["kind"] == "illumination" and door["visible_fraction"] == 1.0
    u, v = int(round(door["u_px"])), int(round(door["v_px"]))
    b, g, r = img[v - 3 : v + 4, u - 3 : u + 4].reshape(-1, 3).astype(float).mean(0)
    assert r > g + 10 > b + 20
    # a steady white LED comes out neutral through mosaic, demosaicing and white balance
    from occjax.sim import LED, Constant, Pose, Scene, render_frame

    led = LED(0, -1, "illumination", (0.0, 0.0, 2.0), 0.3, Constant(), sim.scenario.radiance_e_per_s)
    white, _ = render_frame(Scene([led]), sim.camera, Pose((0.0, 0.0, 0.0)), 0.0, sensor=sim.sensor, noise=False)
    centre = white[int(sim.camera.cy) - 5 : int(sim.camera.cy) + 5, int(sim.camera.cx) - 5 : int(sim.camera.cx) + 5]
    b, g, r = centre.reshape(-1, 3).astype(float).mean(0)
    assert g > 100 and abs(b - g) <= 1 and abs(r - g) <= 1


def test_mosaic_photosites_take_their_channel_share():
    from occjax.sim import LED, Constant, Pose, Scene, SensorModel, render_electrons
    from occjax.sim.scenarios import phone_camera

    cam = phone_camera(0.25)
    sensor = SensorModel(cfa="RGGB", cfa_white=(0.5, 1.0, 0.8))
    led = LED(0, -1, "illumination", (0.0, 0.0, 2.0), 0.3, Constant(), 1e6, rgb=(1.2, 1.0, 0.5))
    e, _ = render_electrons(Scene([led]), cam, Pose((0.0, 0.0, 0.0)), 0.0, sensor=sensor)
    v, u = int(round(cam.cy)) // 2 * 2, int(round(cam.cx)) // 2 * 2  # an R site (even row, even column)
    r, g1, g2, b = e[v, u], e[v, u + 1], e[v + 1, u], e[v + 1, u + 1]
    assert g1 == pytest.approx(g2, rel=1e-3)
    assert r / g1 == pytest.approx(0.5 * 1.2, rel=1e-3) and b / g1 == pytest.approx(0.8 * 0.5, rel=1e-3)


def test_reader_takes_the_full_distortion_model(tone_rec, tmp_path):
    path, _ = tone_rec
    meta = json.loads((path / "meta.json").read_text())
    meta["camera"]["p1"] = "0.1"
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(RecordingError, match="camera.p1"):
        read_recording(bad)


def test_simulate_cli_makes_reduced_phone_recordings(tmp_path, capsys):
    out = tmp_path / "small"
    assert (
        main(["simulate", "--scenario", "phone-photo-2fsook", "--scale", "0.2", "--frames", "2", "--out", str(out)])
        == 0
    )
    rec = read_recording(out)
    assert (rec.width, rec.height) == (605, 806) and rec.read_frame(1).shape == (806, 605, 3)
    assert rec.row_time_s == pytest.approx(15e-6 / 0.2)
    assert main(["simulate", "--scenario", "paper-table3", "--scale", "0.5", "--out", str(tmp_path / "x")]) == 1
    assert "has no scale" in capsys.readouterr().err


def test_tone_calibration_scenario_is_shipped(capsys):
    """(`occjax simulate --scenario tone-calibration` then `occjax calibrate` runs in
    tests/test_calibrate_cli.py::test_focal_end_to_end.)"""
    assert main(["simulate", "--list"]) == 0
    assert "tone-calibration: Calibration set for `occjax calibrate`" in capsys.readouterr().out

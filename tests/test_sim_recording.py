"""Scenarios, determinism, streaming and the ``occjax simulate`` round trip through occjax.io."""

import csv
import hashlib
import types

import cv2
import numpy as np
import pytest

from occjax.cli import main
from occjax.io import read_recording
from occjax.sim import SCENARIOS, Simulation, get_scenario


def digest(img):
    return hashlib.sha256(np.ascontiguousarray(img).tobytes()).hexdigest()


def test_deterministic_per_seed_and_order_free():
    a = Simulation("paper-table3", 6, seed=11)
    b = Simulation("paper-table3", 6, seed=11)
    c = Simulation("paper-table3", 6, seed=12)
    fa = [digest(x) for x in a.frames()]
    assert fa == [digest(x) for x in b.frames()]
    assert fa != [digest(x) for x in c.frames()]
    assert digest(a.frame(4, with_truth=False)[0]) == fa[4]  # any frame on its own, in any order
    assert a.truth_leds_csv() == b.truth_leds_csv() != c.truth_leds_csv()


def test_frames_stream():
    sim = Simulation("paper-walk", 10_000, seed=0)
    gen = sim.frames()
    assert isinstance(gen, types.GeneratorType)
    first = next(gen)
    assert first.shape == (600, 800) and first.dtype == np.uint8
    assert len(sim.trajectory) == 10_000 and len(sim.imu["frame"]) == 10_000


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_every_scenario_renders(name):
    sim = Simulation(name, 2, seed=1)
    img, truth = sim.frame(0)
    cam = sim.camera
    colour = (3,) if sim.sensor.cfa else ()
    assert img.shape == (cam.height, cam.width, *colour) and img.dtype == np.uint8
    vis = [t for t in truth if t["visible"] and t["kind"] != "illumination"]
    assert len(vis) >= 1, name
    assert img.max() > 100 and np.median(img) < 30  # bright LEDs on a dark ceiling
    meta = sim.meta()
    assert meta["modulation"]["scheme"] == sim.scenario.scheme
    if sim.scenario.scheme == "tone":
        assert all(led["tone_hz"] > 0 for led in meta["leds"])


def test_paper_table3_configuration():
    s = get_scenario("paper-table3")
    cam = s.camera
    assert (cam.width, cam.height, cam.fps, cam.exposure_s) == (800, 600, 20.0, 1 / 8000)
    assert 1 / (2 * 4000 * cam.row_time_s) == pytest.approx(3.0) and 1 / (2 * 2000 * cam.row_time_s) == pytest.approx(6)
    kinds = [led.kind for led in s.leds]
    assert kinds.count("occ") >= 3 and kinds.count("illumination") >= 1
    sim = Simulation(s, 3, seed=0)
    z_cam = sim.trajectory.position_m[:, 2]
    z_led = np.array([led.position_m[2] for led in sim.scene.leds])
    assert np.allclose(z_led - z_cam.mean(), 2.0, atol=0.05)
    assert all(abs(led.waveform.clock.offset) <= 0.01 for led in sim.scene.leds if led.kind == "occ")
    assert len({led.waveform.clock.offset for led in sim.scene.leds if led.kind == "occ"}) == 4


def test_distance_sweep_and_calibration_poses():
    sim = Simulation("distance-sweep", 8 * 6, seed=0)
    rows = [r for r in sim.led_truth_rows() if r["led_index"] == 0]
    vertical = sorted({round(sim.scene.leds[0].position_m[2] - r_z, 3) for r_z in sim.trajectory.position_m[:, 2]})
    assert vertical == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0]
    assert all(r["visible"] for r in rows)
    cal = Simulation("calibration", 200, seed=3)
    tilt = np.degrees(np.maximum(np.abs(cal.trajectory.roll), np.abs(cal.trajectory.pitch)))
    assert tilt.max() <= 25.0 and tilt.max() > 18.0
    changes = np.nonzero(np.any(np.diff(cal.trajectory.position_m, axis=0) != 0, axis=1))[0]
    assert np.all(np.diff(changes) >= 5)  # each pose is held for several frames


def read_truth_leds(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def test_cli_writes_a_valid_recording(tmp_path, capsys):
    out = tmp_path / "rec"
    assert main(["simulate", "--scenario", "paper-table3", "--frames", "5", "--seed", "4", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "paper-table3" in printed and "5 frames" in printed
    rec = read_recording(out)
    assert rec.n_frames == 5 and (rec.width, rec.height) == (800, 600)
    assert rec.row_time_s == pytest.approx(1 / 24000) and rec.readout_axis == "rows"
    assert rec.fps == 20.0 and rec.exposure_s == 1 / 8000 and rec.scheme == "2fsook"
    assert rec.camera["fx"] == 650.0 and rec.line_code.f1_hz == 4000.0
    assert rec.meta["simulation"]["seed"] == 4 and rec.meta["simulation"]["scenario"] == "paper-table3"
    assert len(rec.leds) == 4 and rec.truth is not None and rec.imu is not None
    rows = read_truth_leds(rec.extra_path("truth_leds.csv"))
    assert len(rows) == 5 * 6
    ids = {int(r["led_id"]) for r in rows}
    assert ids == {led["id"] for led in rec.leds} | {-1}
    # truth centre of the illumination LEDs vs the blob centroid on the stored frame
    img = rec.read_frame(2)
    for r in rows:
        if int(r["frame"]) != 2 or r["kind"] != "illumination":
            continue
        u, v, a = float(r["ellipse_u_px"]), float(r["ellipse_v_px"]), float(r["semi_major_px"])
        win = img[int(v - a - 5) : int(v + a + 6), int(u - a - 5) : int(u + a + 6)]
        m = cv2.moments((win > 0.5 * win.max()).astype(np.uint8), binaryImage=True)
        cu, cv_ = m["m10"] / m["m00"] + int(u - a - 5), m["m01"] / m["m00"] + int(v - a - 5)
        assert np.hypot(cu - u, cv_ - v) < 0.3
    np.testing.assert_allclose(rec.truth["z_m"], 1.0)
    bias = rec.meta["simulation"]["imu_bias_rad"]["roll"]
    assert abs(np.mean(rec.imu["roll_rad"] - rec.truth["roll_rad"]) - bias) < 0.01


def test_cli_deterministic_and_jpeg(tmp_path):
    args = ["simulate", "--scenario", "tone", "--frames", "3", "--out"]
    for name, seed in (("a", 7), ("b", 7), ("c", 8)):
        assert main([*args, str(tmp_path / name), "--seed", str(seed), "--jpeg", "85"]) == 0
    ra, rb, rc = (read_recording(tmp_path / n) for n in "abc")
    assert ra.frame_names()[0].endswith(".jpg")
    for i in range(3):
        assert np.array_equal(ra.read_frame(i), rb.read_frame(i))
    assert not np.array_equal(ra.read_frame(0), rc.read_frame(0))
    assert ra.extra_path("truth_leds.csv").read_bytes() == rb.extra_path("truth_leds.csv").read_bytes()
    assert all(led["tone_hz"] for led in ra.leds)


def test_motion_during_readout_images_each_led_at_its_own_time():
    """paper-walk: an LED read out late in the frame is imaged where the camera is by then."""
    import cv2 as _cv2

    from occjax.sim.optics import project_points

    sim = Simulation("paper-walk", 60, seed=5)
    assert sim.scenario.motion_during_readout
    shifts, checked = [], 0
    for i in range(10, 60, 7):
        img, truth = sim.frame(i)
        for t in truth:
            if not t["visible"] or t["cut_by_border"]:
                continue
            led = sim.scene.leds[t["led_index"]]
            # truth time = t_frame + centre line * t_r + exposure / 2, and the pose at that time
            assert t["t_led_s"] == pytest.approx(
                t["t_frame_s"] + t["v_px"] * sim.camera.row_time_s + sim.camera.exposure_s / 2, abs=2e-6
            )
            uv_t, _ = project_points(led.position_m[None], sim.camera, sim.trajectory.pose_at(t["t_led_s"], 20.0))
            np.testing.assert_allclose([t["u_px"], t["v_px"]], uv_t[0], atol=0.05)
            uv_0, _ = project_points(led.position_m[None], sim.camera, sim.trajectory.pose(i))
            shifts.append(np.hypot(*(uv_t[0] - uv_0[0])))
            if t["kind"] == "illumination" and checked < 4:  # the rendered blob sits at the truth
                a = t["semi_major_px"]
                u0, v0 = int(t["ellipse_u_px"] - a - 5), int(t["ellipse_v_px"] - a - 5)
                win = img[v0 : v0 + int(2 * a + 11), u0 : u0 + int(2 * a + 11)]
                m = _cv2.moments((win > 0.5 * win.max()).astype(np.uint8), binaryImage=True)
                c = np.array([m["m10"] / m["m00"] + u0, m["m01"] / m["m00"] + v0])
                assert np.hypot(*(c - [t["ellipse_u_px"], t["ellipse_v_px"]])) < 0.3
                checked += 1
    assert checked >= 2 and max(shifts) > 0.3  # the skew is real and resolvable


def test_frame_jitter():
    sim = Simulation("phone-1080p", 400, seed=1)
    d = sim.t_frames - np.arange(400) / 30.0
    assert 35e-6 < d.std() < 65e-6
    np.testing.assert_array_equal(sim.imu["t_s"], sim.t_frames)
    assert Simulation("paper-table3", 5, seed=1).t_frame(3) == 3 / 20.0

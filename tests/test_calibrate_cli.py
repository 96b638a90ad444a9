"""End to end: simulated captures -> occjax calibrate (decoder, static segments, bundle) ->
calibration file; row time with --known-hz; the --points path; refusal of a degenerate set."""

import csv
import dataclasses
import json
import shlex
from pathlib import Path

import numpy as np
import pytest

import occjax  # noqa: F401
from occjax.calibrate import load_calibration
from occjax.cli import main
from occjax.sim import scenarios as S
from occjax.sim import trajectory as T
from occjax.sim.simulation import Simulation

F_TRUE = 650.0  # the paper camera of occjax.sim.scenarios


@pytest.fixture(scope="module")
def calib_rec(tmp_path_factory):
    p = tmp_path_factory.mktemp("rec") / "cal"
    # the shipped scenario, through the CLI: `occjax simulate` then `occjax calibrate` (issue 16)
    assert main(["simulate", "--scenario", "tone-calibration", "--frames", "60", "--seed", "3", "--out", str(p)]) == 0
    return p


@pytest.fixture(scope="module")
def rowtime_rec(tmp_path_factory):
    p = tmp_path_factory.mktemp("rec") / "rt"
    sc = dataclasses.replace(
        S.tone(),
        name="rowtime",
        leds=(S.LedSpec("tone", (0.0, 0.0, S.CEILING_Z), 1, tone_hz=2000.0),),
        trajectory=lambda n, fps, rng: T.calibration(n, 4, (0.0, 0.0, S.HAND_Z), (0.2, 0.2, 0.3), np.radians(10), rng),
    )
    sim = Simulation(sc, 12, 5, jpeg_in_render=False)
    sim.write(p)
    return p, sim.camera.row_time_s


def test_focal_end_to_end(calib_rec, tmp_path, capsys):
    """The recording's camera.fx is 8 % off (700 px): calibrate starts from it (no --f-init
    needed, it says so on stderr with its progress) and the data bring the estimate to 650 px."""
    from conftest import make_variant

    meta = json.loads((calib_rec / "meta.json").read_text())
    rec = make_variant(calib_rec, tmp_path / "fx700", camera={**meta["camera"], "fx": 700.0, "fy": 700.0})
    out = tmp_path / "cal.json"
    assert main(["calibrate", str(rec), "--out", str(out), "--json"]) == 0
    cap = capsys.readouterr()
    d = json.loads(cap.out)
    assert d["init_method"] == "given" and d["f_init"] == 700.0
    assert "initial focal length 700.0 px (meta.json camera.fx)" in cap.err
    assert "decoding 60 frames" in cap.err and "bundle adjustment:" in cap.err
    assert {"focal_px", "sigma_focal_px", "frames_used"} <= set(d)
    assert d["frames_used"] >= 6 and d["poses"] >= 8
    assert abs(d["focal_px"] - F_TRUE) < max(3 * d["sigma_focal_px"], 0.003 * F_TRUE)
    assert d["sigma_focal_px"] / F_TRUE < 0.01
    cal = load_calibration(out)
    assert cal["focal_px"] == pytest.approx(d["focal_px"]) and cal["resolution"] == [800, 600]


def test_row_time_end_to_end(rowtime_rec, tmp_path, capsys):
    rec, truth = rowtime_rec
    out = tmp_path / "rt.json"
    from occjax.calibrate import make_calibration, write_calibration

    write_calibration(out, make_calibration((800, 600), focal_px=651.0, sigma_focal_px=1.0, source="focal run"))
    # the scenario's LED clock is off by U(+-0.1 %): its sigma 0.058 % goes in (the bands' own is ~0.01 %)
    argv = ["calibrate", "--row-time", str(rec), "--known-hz", "2000", "--known-hz-sigma-rel", "0.00058"]
    assert main([*argv, "--json", "--out", str(out)]) == 0
    d = json.loads(capsys.readouterr().out)
    assert abs(d["row_time_s"] / truth - 1) < 0.005
    assert abs(d["row_time_s"] - truth) < 4 * d["sigma_row_time_s"]
    assert d["status"] == "ok" and d["recorded_row_time_s"] == truth
    merged = load_calibration(out)  # merged into the existing focal calibration
    assert merged["row_time_s"] == pytest.approx(d["row_time_s"]) and merged["focal_px"] == 651.0
    capsys.readouterr()
    assert main(["calibrate", "--row-time", str(rec), "--known-hz", "2000"]) == 0
    assert "row_time_s =" in capsys.readouterr().out


def test_points_csv_path_and_refusal(calib_rec, tmp_path, capsys):
    """--points: precomputed centres (here: exact projections of a fronto-parallel set, all at one
    distance) -> refused with the reason; then a tilted set is accepted."""
    from occjax.calibrate.identifiability import random_capture_set
    from occjax.io import read_recording

    rec = read_recording(calib_rec)
    ids = sorted(rec.led_positions())
    leds = np.array([rec.led_positions()[i] for i in ids])
    rng = np.random.default_rng(0)
    for tilt, ok in ((0.0, False), (25.0, True)):
        cs = random_capture_set(
            rng, 12, tilt, leds=leds, dist_m=(2.0, 2.0), image_size=(800, 600), cx=399.5, cy=299.5, focal_px=F_TRUE
        )
        p = tmp_path / f"pts{tilt}.csv"
        with p.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["frame", "id", "u_px", "v_px", "sigma_px"])
            for f in range(12):
                for k in np.nonzero(cs["mask"][f])[0]:
                    u, v = cs["uv"][f, k] + rng.normal(0, 0.3, 2)
                    w.writerow([f, ids[k], u, v, 0.3])
        init = ["--device", "LG Nexus 5"] if ok else ["--f-init", "600"]  # device database: f_init 695 px
        rc = main(["calibrate", str(calib_rec), "--points", str(p), "--no-segments", "--json", *init])
        out = capsys.readouterr()
        if ok:
            d = json.loads(out.out)
            assert rc == 0 and abs(d["focal_px"] - F_TRUE) < 3 * d["sigma_focal_px"]
            assert d["init_method"] == "given" and d["f_init"] == pytest.approx(2835.7 * 800 / 3264, abs=0.1)
        else:
            assert rc == 1 and "not determined" in out.err and "tilt" in out.err


def test_errors_are_clear(calib_rec, capsys):
    assert main(["calibrate", "--row-time", str(calib_rec), "--max-frames", "0"]) == 1
    assert "--max-frames" in capsys.readouterr().err
    assert main(["calibrate"]) == 1


def test_row_time_from_the_tone_map(calib_rec, capsys):
    """The focal capture's 9 tone beacons (1000..3000 Hz, clocks U(+-0.1 %)) give the row time too:
    the LED map's tones are matched to the bands by their ratios, no --known-hz."""
    from occjax.io import read_recording

    truth = read_recording(calib_rec).row_time_s
    argv = ["calibrate", "--row-time", str(calib_rec), "--known-hz-sigma-rel", "0.00058", "--json", "--no-progress"]
    assert main(argv) == 0
    d = json.loads(capsys.readouterr().out)
    assert len(d["tones_hz"]) >= 5 and d["status"] == "ok", d["warnings"]
    assert abs(d["row_time_s"] / truth - 1) < 5e-4 and abs(d["row_time_s"] - truth) < 3 * d["sigma_row_time_s"]


def _readme_calibration_commands():
    """The README's 'calibration from the CLI alone' block: [argv, ...] without the leading occjax."""
    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    block = text.split("calibration scenario")[1].split("```bash")[1].split("```")[0]
    return [shlex.split(line.split("#")[0])[1:] for line in block.strip().splitlines()]


def test_the_readme_calibrates_the_shipped_scenario_from_the_cli_alone(calib_rec, tmp_path, capsys):
    """README.md's three commands, as written (the recording path swapped): simulate is this
    module's fixture; focal length and row time come out within 3 sigma of the truth."""
    sim, focal, row = _readme_calibration_commands()
    assert sim[:-1] == ["simulate", "--scenario", "tone-calibration", "--frames", "60", "--seed", "3", "--out"]
    out = tmp_path / "cal.json"
    swap = {sim[-1]: str(calib_rec), "/tmp/cal.json": str(out)}
    for argv in (focal, row):
        assert main([swap.get(a, a) for a in argv] + ["--no-progress"]) == 0
    capsys.readouterr()
    cal = json.loads(out.read_text())
    assert abs(cal["focal_px"] - F_TRUE) < 3 * cal["sigma_focal_px"]
    from occjax.io import read_recording

    row_time = read_recording(calib_rec).row_time_s  # the simulator's (41.67 us)
    assert abs(cal["row_time_s"] - row_time) < 3 * cal["sigma_row_time_s"]

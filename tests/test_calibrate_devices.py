"""Device database lookup and the occjax-calibration/1 result format."""

import json

import pytest

from occjax.calibrate import (
    DeviceNotFound,
    device_intrinsics,
    find_device,
    list_devices,
    load_calibration,
    make_calibration,
    merge_calibrations,
    scale_calibration,
    write_calibration,
)
from occjax.calibrate.devices import load_database


@pytest.mark.parametrize(
    "query,model",
    [
        ("Nexus 5", "LG Nexus 5"),
        ("nexus5", "LG Nexus 5"),
        ("  LG-D821 ", "LG Nexus 5"),
        ("hammerhead", "LG Nexus 5"),
        ("GOOGLE pixel", "Google Pixel"),
        ("Pixel", "Google Pixel"),
        ("pixel 3", "Google Pixel 3"),
        ("LGE Nexus 5 (hammerhead)", "LG Nexus 5"),
        ("iphone6s", "Apple iPhone 6s"),
    ],
)
def test_lookup_is_case_and_spacing_insensitive(query, model):
    assert find_device(query)["model"] == model


@pytest.mark.parametrize(
    "query,suggest",
    [
        ("Nexsu 5", "LG Nexus 5"),
        ("Pixle", "Google Pixel"),
        ("galaxy s33", "Samsung Galaxy S3"),
        ("Pixel 3a", "Google Pixel 3"),
    ],
)
def test_did_you_mean(query, suggest):
    with pytest.raises(DeviceNotFound, match="did you mean") as e:
        find_device(query)
    assert suggest in e.value.suggestions


def test_unknown_device_without_suggestion():
    with pytest.raises(DeviceNotFound, match="unknown device"):
        find_device("zzzzqqqq")


def test_database_numbers_are_consistent_with_their_derivation():
    db = load_database()
    assert {"LG Nexus 5", "Google Pixel"} <= set(list_devices())
    for d in db["devices"]:
        W0, _ = d["native_resolution"]
        f0 = d["focal_length_mm"]["value"] / (d["pixel_pitch_um"]["value"] * 1e-3)
        assert d["verified_here"] is False
        for r in d["resolutions"]:
            w, h = r["resolution"]
            assert r["focal_px"]["value"] == pytest.approx(f0 * w / W0, abs=0.06)
            assert r["focal_px"]["derived"] is True and r["focal_px"]["source"] and r["focal_px"]["how"]
            assert r["cx"]["value"] == (w - 1) / 2
            rt = r["row_time_s"]
            assert rt["value"] is None or (5e-6 < rt["value"] < 1e-4 and rt["source"])


def test_device_intrinsics_scaling():
    nat = device_intrinsics("Nexus 5")
    assert nat["focal_px"] == pytest.approx(3.97 / 1.4e-3, abs=0.1)
    listed = device_intrinsics("Nexus 5", (800, 600))
    assert listed["focal_px"] == pytest.approx(nat["focal_px"] * 800 / 3264, abs=0.06)
    portrait = device_intrinsics("Nexus 5", (600, 800))  # not listed: long-side scaling
    assert portrait["focal_px"] == pytest.approx(nat["focal_px"] * 800 / 3264, rel=1e-9)
    assert portrait["cx"] == 299.5 and portrait["row_time_s"] is None
    s3 = device_intrinsics("Galaxy S3", (1920, 1080))
    assert s3["row_time_s"] == pytest.approx(30.25e-6) and s3["sigma_row_time_s"] == pytest.approx(0.68e-6)


def test_calibration_roundtrip_merge_scale(tmp_path):
    a = make_calibration(
        (800, 600), focal_px=650.0, sigma_focal_px=1.5, cx=399.5, cy=299.5, frames_used=20, source="test"
    )
    p = write_calibration(tmp_path / "cal.json", a)
    b = load_calibration(p)
    assert b["focal_px"] == 650.0 and b["row_time_s"] is None and b["resolution"] == [800, 600]
    m = merge_calibrations(b, make_calibration((800, 600), row_time_s=4e-5, sigma_row_time_s=1e-8, source="rt"))
    assert m["focal_px"] == 650.0 and m["row_time_s"] == 4e-5 and "rt" in m["source"]
    s = scale_calibration(m, (1600, 1200))
    assert s["focal_px"] == 1300.0 and s["cx"] == pytest.approx(799.5) and s["row_time_s"] == pytest.approx(2e-5)
    # locate/fit call load_calibration(path, width=, height=)
    assert load_calibration(p, width=1600, height=1200)["focal_px"] == 1300.0
    rot = load_calibration(p, width=600, height=800)
    assert rot["focal_px"] == 650.0 and rot["cx"] == 299.5 and rot["cy"] == 399.5
    with pytest.raises(ValueError, match="aspect ratio"):
        load_calibration(p, width=1920, height=1080)


@pytest.mark.parametrize(
    "patch,field",
    [
        ({"format": "x"}, "format"),
        ({"resolution": [800]}, "resolution"),
        ({"focal_px": -1}, "focal_px"),
        ({"focal_px": None, "row_time_s": None}, "focal_px"),
        ({"sigma_focal_px": "a"}, "sigma_focal_px"),
        ({"frames_used": 1.5}, "frames_used"),
    ],
)
def test_bad_calibration_files_name_the_field(tmp_path, patch, field):
    d = {"format": "occjax-calibration/1", "resolution": [800, 600], "focal_px": 650.0}
    d.update(patch)
    p = tmp_path / "c.json"
    p.write_text(json.dumps(d))
    with pytest.raises(ValueError, match=f"c.json: field '{field}'"):
        load_calibration(p)


def test_package_database_is_built_from_the_calibration_source():
    """calibration/devices.json is the source of truth; the package data is its build, unchanged."""
    import json
    from pathlib import Path

    from occjax.calibrate.devices import build_database

    src = Path(__file__).resolve().parents[1] / "calibration" / "devices.json"
    assert build_database(json.loads(src.read_text())) == load_database()

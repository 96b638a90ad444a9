"""Build ``occjax/calibrate/data/devices.json`` from the per-device base figures below.

Every per-resolution number is derived here from the base figures (focal length in mm and pixel
pitch, both as published) so the arithmetic is reproducible; re-run after editing BASE:

    python scripts/calibration_devices_build.py
"""

from __future__ import annotations

import json
from pathlib import Path

SPEC = "spec figure as commonly published (EXIF FocalLength of the phone's photos / manufacturer sensor data)"
RINGABY = (
    "E. Ringaby, P.-E. Forssen, 'Efficient video rectification and stabilisation for cell-phones', "
    "IJCV 96:335-352, 2011, Table 1 (LED panel + function generator)"
)
OTH = (
    "L. Oth, P. Furgale, L. Kneip, R. Siegwart, 'Rolling shutter camera calibration', CVPR 2013, "
    "Table (line delay, checkerboard)"
)
HUAI = (
    "kalibr fork JzHuai0108/kalibr, doc/rolling-shutter-table.md, Table 4 (LED panel, line delay "
    "measured by the fork's author)"
)

# model, aliases, camera, sensor, native (w, h), pitch_um, focal_mm, row-time measurements
BASE = [
    dict(
        model="LG Nexus 5",
        aliases=["Nexus 5", "hammerhead", "LG-D820", "LG-D821"],
        camera="rear",
        sensor="Sony IMX179 (8 MP)",
        native=[3264, 2448],
        pitch_um=1.4,
        focal_mm=3.97,
        paper="Le & Jang 2019 (the paper's phone, Android Camera2 API, 800x600 / 600x800 captures)",
        row=[],
    ),
    dict(
        model="Google Pixel",
        aliases=["Pixel", "Pixel XL", "sailfish", "marlin", "Google Pixel XL"],
        camera="rear",
        sensor="Sony IMX378 (12.3 MP)",
        native=[4032, 3024],
        pitch_um=1.55,
        focal_mm=4.67,
        paper="Le & Jang 2019 (the paper's phone)",
        row=[],
    ),
    dict(
        model="Google Pixel 3",
        aliases=["Pixel 3", "blueline", "Pixel 3 XL", "crosshatch"],
        camera="rear",
        sensor="Sony IMX363 (12.2 MP)",
        native=[4032, 3024],
        pitch_um=1.4,
        focal_mm=4.44,
        row=[],
    ),
    dict(
        model="Samsung Galaxy S3",
        aliases=["Galaxy S3", "GT-I9300", "SIII", "Galaxy S III"],
        camera="rear",
        sensor="8 MP",
        native=[3264, 2448],
        pitch_um=1.4,
        focal_mm=3.7,
        row=[
            dict(
                resolution=[1920, 1080],
                line_delay_us=30.25,
                sigma_us=0.68,
                source=OTH,
                note="Deshaker (G. Thalin) reports 30.00 ms frame readout at 1920x1080 = 27.8 us/row: "
                "the two published figures differ by 9%",
            )
        ],
    ),
    dict(
        model="Apple iPhone 4",
        aliases=["iPhone 4", "iPhone3,1"],
        camera="rear",
        sensor="OmniVision OV5650 (5 MP)",
        native=[2592, 1936],
        pitch_um=1.75,
        focal_mm=3.85,
        row=[
            dict(
                resolution=[1280, 720],
                frame_readout_ms=31.98,
                sigma_ms=0.25,
                source=RINGABY,
                note="unit #1 of two; unit #2 gave 32.37 +- 0.27 ms",
            )
        ],
    ),
    dict(
        model="Apple iPhone 4S",
        aliases=["iPhone 4S", "iPhone4,1"],
        camera="rear",
        sensor="Sony IMX145 (8 MP)",
        native=[3264, 2448],
        pitch_um=1.4,
        focal_mm=4.28,
        row=[dict(resolution=[1920, 1080], line_delay_us=24.12, sigma_us=0.52, source=OTH)],
    ),
    dict(
        model="Apple iPhone 6s",
        aliases=["iPhone 6s", "iPhone8,1"],
        camera="rear",
        sensor="12 MP",
        native=[4032, 3024],
        pitch_um=1.22,
        focal_mm=4.15,
        row=[dict(resolution=[1280, 720], line_delay_us=20.85, sigma_us=0.49, source=HUAI)],
    ),
]

RESOLUTIONS = [None, [1920, 1080], [1280, 720], [800, 600], [640, 480]]


def entry(d):
    W0, H0 = d["native"]
    f0 = d["focal_mm"] / (d["pitch_um"] * 1e-3)
    out = []
    for res in RESOLUTIONS:
        w, h = (W0, H0) if res is None else res
        scale = w / W0
        crop = abs(w / h - W0 / H0) > 1e-3
        how = (
            f"{d['focal_mm']} mm / {d['pitch_um']} um = {f0:.1f} px at the native {W0}x{H0}"
            + ("" if res is None else f", scaled by {w}/{W0}")
            + (
                " assuming the mode keeps the full sensor width and crops rows (video modes with "
                "stabilisation crop more: then f is larger)"
                if crop
                else ""
            )
        )
        r = dict(
            resolution=[w, h],
            focal_px=dict(value=round(f0 * scale, 1), derived=True, how=how, source=SPEC),
            cx=dict(value=(w - 1) / 2, derived=True, how="image centre (assumed, not measured)"),
            cy=dict(value=(h - 1) / 2, derived=True, how="image centre (assumed, not measured)"),
            row_time_s=dict(value=None, how="unknown for this mode: measure it with occjax calibrate --row-time"),
        )
        for m in d["row"]:
            if m["resolution"] == [w, h]:
                if "line_delay_us" in m:
                    v, s, how = m["line_delay_us"] * 1e-6, m["sigma_us"] * 1e-6, "published line delay"
                else:
                    v = m["frame_readout_ms"] * 1e-3 / h
                    s = m["sigma_ms"] * 1e-3 / h
                    how = f"published frame readout time {m['frame_readout_ms']} ms / {h} rows"
                r["row_time_s"] = dict(
                    value=v,
                    sigma=s,
                    derived=False,
                    measured_by="third party",
                    how=how,
                    source=m["source"],
                    **({"note": m["note"]} if "note" in m else {}),
                )
        out.append(r)
    dev = dict(
        model=d["model"],
        aliases=d["aliases"],
        camera=d["camera"],
        sensor=d["sensor"],
        native_resolution=d["native"],
        pixel_pitch_um=dict(value=d["pitch_um"], source=SPEC),
        focal_length_mm=dict(value=d["focal_mm"], source=SPEC),
        verified_here=False,
        resolutions=out,
    )
    if "paper" in d:
        dev["used_by"] = d["paper"]
    return dev


def main():
    db = dict(
        format="occjax-devices/1",
        note=(
            "Device database: per model and resolution, focal length (px), principal point and row "
            "(line) read-out time, each with its source and derivation. Focal lengths are DERIVED from "
            "published focal length and pixel pitch (not measured here, not verified against a "
            "primary datasheet in this project): expect a few % error (focus breathing, crop modes, "
            "rounding of the published mm figure). Read-out times are third-party measurements for "
            "the stated mode only. Calibrate your own phone (occjax calibrate) for better than ~3%."
        ),
        devices=[entry(d) for d in BASE],
    )
    p = Path(__file__).resolve().parents[1] / "occjax" / "calibrate" / "data" / "devices.json"
    p.write_text(json.dumps(db, indent=1) + "\n")
    print(f"wrote {p} ({len(db['devices'])} devices)")


if __name__ == "__main__":
    main()

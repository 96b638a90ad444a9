"""Measured symbol error rate of the decoder on simulated frames, for comparison with the
model BER = Q(sqrt(SNR)) of :mod:`occjax.study.channel`.

Frames of the simulator's ``paper-table3`` scenario (its four OCC LEDs, 17 cm, on a 3 m ceiling)
are rendered with the camera looking straight up at a given distance below the ceiling and a given
exposure; every visible, uncut OCC LED whose frame holds no symbol boundary is one trial. The
decoder (:func:`occjax.decode.decode_frame`, pixels and metadata only) is matched to the LED by the
nearest region centre (within the LED's semi-major axis); a wrong or missing symbol counts as an
error (``erasure`` counts the missing ones separately).
"""

from __future__ import annotations

import dataclasses

import numpy as np


def measured_ser(distances_m, exposures_s, n_frames: int, seed: int = 0) -> list[dict]:
    from occjax.decode import decode_frame
    from occjax.sim import Pose, get_scenario, render_frame

    sc = get_scenario("paper-table3")
    code = sc.code
    rows = []
    rng = np.random.default_rng(seed)
    for T in exposures_s:
        cam = dataclasses.replace(sc.camera, exposure_s=float(T))
        for D in distances_m:
            scene = sc.scene(rng)
            ceiling = max(float(led.position_m[2]) for led in scene.leds)
            n = err = erase = 0
            for k in range(n_frames):
                pose = Pose((float(rng.uniform(-0.05, 0.05)), float(rng.uniform(-0.05, 0.05)), ceiling - float(D)))
                t = k / cam.fps
                img, truth = render_frame(scene, cam, pose, t, rng=rng, sensor=sc.sensor, frame=k)
                regs = decode_frame(img, cam.row_time_s, (code.f0_hz, code.f1_hz), exposure_s=cam.exposure_s)
                for tr in truth:
                    if tr["kind"] != "occ" or not tr["visible"] or tr["cut_by_border"] or tr["boundary_in_image"]:
                        continue
                    sym = int(tr["symbol"])
                    n += 1
                    best = None
                    for r in regs:
                        dd = np.hypot(r["center_px"][0] - tr["ellipse_u_px"], r["center_px"][1] - tr["ellipse_v_px"])
                        if dd < max(tr["semi_major_px"], 3.0) and (best is None or dd < best[0]):
                            best = (dd, r)
                    got = None if best is None else best[1]["symbol"]
                    if got is None:
                        erase += 1
                        err += 1
                    elif int(got) != sym:
                        err += 1
            rows.append(
                dict(
                    exposure_s=float(T),
                    distance_m=float(D),
                    trials=n,
                    errors=err,
                    erasures=erase,
                    ser=err / n if n else float("nan"),
                )
            )
    return rows

"""Row-time calibration accuracy on renders with known truth, and sigma honesty.

Parts (each row: |error| max / rms over seeds, mean reported sigma, share within 1 / 3 sigma):

1. whole-sensor flicker frames (occjax.sim.flicker, exact exposure integrals) at settings we did
   not tune on: resolution, line time 5-40 us, exposure, duty, JPEG + tone curve, column read-out;
2. error vs band count (line time at 1 kHz over a 1080-line frame) and vs frames averaged
   (figure docs/figures/rowtime_accuracy.png);
3. the worst case: exposure shorter than a line (edges sharper than the line sampling) scanned
   over band frequencies, exact profiles of 1080 and 139 lines;
4. a wrong --known-hz (0.1 % .. 22 % off) on the 1080p frame with the recording's row time: share flagged;
   LED discs: one tone LED, 12 frames (occjax.sim tone scenario, three cameras);
5. several tones at once: the tone scenario's 5 beacons matched by ratio, exact clocks and
   crystal clocks U(+-0.1 %) with and without --known-hz-sigma-rel.

    python scripts/calibrate_rowtime_study.py [--trials 10] [--out benchmarks/results/calibrate_rowtime_study.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np

import occjax  # noqa: F401
from occjax.calibrate.rowtime import calibrate_row_time
from occjax.decode.rowtime import band_fit
from occjax.sim import scenarios as S
from occjax.sim import trajectory as T
from occjax.sim.flicker import FlickerCapture, FlickerTone, on_time
from occjax.sim.sensor import SensorModel
from occjax.sim.simulation import Simulation

JPEG = SensorModel(gain_dn_per_e=0.04, jpeg_quality=70, gamma=2.2)
FLICKER_CASES = {
    "1080p 1 kHz 20 us 1/8000 s": dict(),
    "1080p 1 kHz 10 us": dict(row_time_s=10e-6),
    "1080p 1 kHz 40 us 1/2000 s": dict(row_time_s=40e-6, exposure_s=1 / 2000),
    "1080p JPEG q70 gamma 2.2": dict(sensor=JPEG),
    "1080p duty 0.2, 1/800 s (f te = 1.25)": dict(
        tones=(FlickerTone(1000.0, duty=0.2),), exposure_s=1 / 800, flux_e_per_s=3e6
    ),
    "720p column read-out 25 us": dict(readout_axis="cols", width=1280, height=720, row_time_s=25e-6),
    "4K 8 us 2 kHz": dict(width=3840, height=2160, row_time_s=8e-6, tones=(FlickerTone(2000.0),)),
    "480p 30 us strong vignetting": dict(width=640, height=480, row_time_s=30e-6, vignetting_f_px=500.0),
    "1080p two LEDs in two zones (1000, 1370 Hz)": dict(tones=(FlickerTone(1000.0), FlickerTone(1370.0)), zones=True),
}


def _stats(rel, z, sig):
    rel, z = np.asarray(rel), np.abs(np.asarray(z))
    return dict(
        n=len(rel),
        max_abs_rel_err=float(np.abs(rel).max()),
        rms_rel_err=float(np.sqrt(np.mean(rel**2))),
        mean_rel_sigma=float(np.mean(sig)),
        within_1sigma=float(np.mean(z <= 1)),
        within_3sigma=float(np.mean(z <= 3)),
    )


def flicker_case(kw, trials, n_frames=1):
    cap = FlickerCapture(**kw)
    tones = [t.freq_hz for t in cap.tones]
    rel, z, sig, secs = [], [], [], []
    for seed in range(trials):
        rng = np.random.default_rng(seed)
        frames = [cap.render(rng, t_frame=rng.uniform(0, 1) + k / 30) for k in range(n_frames)]
        t0 = time.perf_counter()
        r = calibrate_row_time(frames, tones_hz=tones, readout_axis=cap.readout_axis)
        secs.append((time.perf_counter() - t0) / n_frames)
        rel.append(r.row_time_s / cap.row_time_s - 1)
        z.append((r.row_time_s - cap.row_time_s) / r.sigma_row_time_s)
        sig.append(r.sigma_row_time_s / r.row_time_s)
    return dict(_stats(rel, z, sig), frames=n_frames, seconds_per_frame=float(np.median(secs)))


def sharp_edge_scan(n_lines, te_lines, n_nu=300, seed=0):
    """Exact profiles (noise 1e-4) over band frequencies 0.0095..0.101: worst |error|, 95th percentile."""
    rng = np.random.default_rng(seed)
    err = []
    for nu in np.linspace(max(0.0095, 2.0 / n_lines), 0.101, n_nu):  # >= 2 band periods in the record
        tone = FlickerTone(2000.0, phase_cycles=rng.uniform())
        tr = nu / 2000.0
        y = on_time(tone, np.arange(n_lines) * tr, te_lines * tr)
        y = y / y.mean() - 1 + 1e-4 * rng.normal(size=n_lines)
        t = np.arange(float(n_lines))[None]
        f = band_fit(t, y[None], np.ones_like(t), np.array([nu * (1 + 1e-4)]))
        err.append(f["nu"][0] / nu - 1)
    err = np.abs(err)
    return dict(
        n_lines=n_lines,
        exposure_lines=te_lines,
        worst_abs_rel_err=float(err.max()),
        p95_abs_rel_err=float(np.percentile(err, 95)),
        median_abs_rel_err=float(np.median(err)),
    )


def led_scenario(row_time_s, hz):
    base = S.tone()
    cam = dataclasses.replace(base.camera, row_time_s=row_time_s)
    return dataclasses.replace(
        base,
        name="rowtime",
        camera=cam,
        leds=(S.LedSpec("tone", (0.0, 0.0, S.CEILING_Z), 1, tone_hz=hz),),
        trajectory=lambda n, fps, rng: T.calibration(n, 4, (0.0, 0.0, S.HAND_Z), (0.2, 0.2, 0.3), np.radians(10), rng),
    )


def sim_case(scenario, trials, frames, clock_sigma_rel):
    rel, z, zc, sig, status = [], [], [], [], []
    for seed in range(trials):
        sim = Simulation(scenario, frames, seed, jpeg_in_render=False)
        tones = sorted({led.tone_hz for led in scenario.leds if led.kind == "tone"})
        truth = sim.camera.row_time_s
        fr = list(sim.frames())
        r = calibrate_row_time(fr, tones_hz=tones, recorded_row_time_s=truth)
        rc = calibrate_row_time(fr, tones_hz=tones, recorded_row_time_s=truth, known_hz_rel_sigma=clock_sigma_rel)
        rel.append(r.row_time_s / truth - 1)
        z.append((r.row_time_s - truth) / r.sigma_row_time_s)
        zc.append((rc.row_time_s - truth) / rc.sigma_row_time_s)
        sig.append(r.sigma_row_time_s / r.row_time_s)
        status.append((r.status, rc.status))
    out = _stats(rel, z, sig)
    zc = np.abs(zc)
    out.update(
        frames=frames,
        within_1sigma_with_clock_sigma=float(np.mean(zc <= 1)),
        within_3sigma_with_clock_sigma=float(np.mean(zc <= 3)),
        status_ok=float(np.mean([s[0] == "ok" for s in status])),
        status_ok_with_clock_sigma=float(np.mean([s[1] == "ok" for s in status])),
    )
    return out


def figure(path, vs_bands, vs_frames):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    b = np.array([r["bands"] for r in vs_bands])
    ax[0].semilogy(b, [r["max_abs_rel_err"] * 100 for r in vs_bands], "o-", label="max |error| over seeds")
    ax[0].semilogy(b, [r["rms_rel_err"] * 100 for r in vs_bands], "s-", label="rms error")
    ax[0].semilogy(b, [r["mean_rel_sigma"] * 100 for r in vs_bands], "^--", label="mean reported sigma")
    ax[0].axhline(0.05, color="k", lw=0.8, ls=":", label="target 0.05 %")
    ax[0].set(xlabel="band periods in the frame (1080 lines, 1 kHz, 5-40 us)", ylabel="row time error (%)")
    ax[0].set_title("one whole-sensor frame")
    ax[0].legend(fontsize=8)
    n = np.array([r["frames"] for r in vs_frames])
    ax[1].loglog(n, [r["max_abs_rel_err"] * 100 for r in vs_frames], "o-", label="max |error|")
    ax[1].loglog(n, [r["rms_rel_err"] * 100 for r in vs_frames], "s-", label="rms error")
    ax[1].loglog(n, [r["mean_rel_sigma"] * 100 for r in vs_frames], "^--", label="mean reported sigma")
    ax[1].axhline(0.05, color="k", lw=0.8, ls=":")
    ax[1].set(xlabel="frames of a video combined", ylabel="row time error (%)")
    ax[1].set_title("1080p JPEG q70, 20 us, 1 kHz")
    ax[1].legend(fontsize=8)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--out", default="benchmarks/results/calibrate_rowtime_study.json")
    ap.add_argument("--figure", default="docs/figures/rowtime_accuracy.png")
    a = ap.parse_args()
    res = {
        "flicker": {},
        "vs_bands": [],
        "vs_frames": [],
        "sharp_edges": [],
        "wrong_known_hz": [],
        "led_disc": [],
        "tones": {},
    }
    for name, kw in FLICKER_CASES.items():
        res["flicker"][name] = flicker_case(kw, a.trials)
        print(name, json.dumps(res["flicker"][name]), flush=True)
    for rt in (5e-6, 7.5e-6, 10e-6, 15e-6, 20e-6, 30e-6, 40e-6):
        row = dict(flicker_case(dict(row_time_s=rt), a.trials), row_time_s=rt, bands=1080 * 1000 * rt)
        res["vs_bands"].append(row)
        print("bands", json.dumps(row), flush=True)
    for n in (1, 2, 5, 10, 20):
        row = flicker_case(dict(sensor=JPEG), max(3, a.trials // 2), n_frames=n)
        res["vs_frames"].append(row)
        print("frames", json.dumps(row), flush=True)
    for n_lines in (1080, 139):
        for te in (0.3, 1.0, 2.0, 4.0):
            row = sharp_edge_scan(n_lines, te)
            res["sharp_edges"].append(row)
            print("sharp", json.dumps(row), flush=True)
    cap = FlickerCapture()
    for wrong in (1.001, 1.005, 1.02, 1.22):
        flagged = []
        for seed in range(a.trials):
            rng = np.random.default_rng(100 + seed)
            img = cap.render(rng, t_frame=rng.uniform(0, 1))
            r = calibrate_row_time([img], 1000.0 * wrong, recorded_row_time_s=cap.row_time_s)
            flagged.append(r.status != "ok" and any("disagrees with the recording" in w for w in r.warnings))
        res["wrong_known_hz"].append(dict(known_hz_over_true=wrong, share_flagged=float(np.mean(flagged))))
        print("wrong", json.dumps(res["wrong_known_hz"][-1]), flush=True)
    for rt, hz in ((41.67e-6, 2000.0), (20e-6, 3000.0), (10e-6, 5000.0)):
        row = dict(sim_case(led_scenario(rt, hz), a.trials, 12, 1e-3 / np.sqrt(3)), row_time_s=rt, known_hz=hz)
        res["led_disc"].append(row)
        print("led", json.dumps(row), flush=True)
    for clock in (0.0, 1e-3):
        sc = dataclasses.replace(S.tone(), clock_max_offset=clock)
        row = dict(sim_case(sc, a.trials, 8, max(clock, 1e-12) / np.sqrt(3)), clock_max_offset=clock)
        res["tones"][f"clock +-{clock:g}"] = row
        print("tones", json.dumps(row), flush=True)
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(res, indent=1))
    figure(a.figure, res["vs_bands"], res["vs_frames"])


if __name__ == "__main__":
    main()

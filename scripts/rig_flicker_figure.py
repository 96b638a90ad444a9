"""Flicker of the rig's LED waveforms, measured from the firmware's own pin edges under simavr.

For each subcarrier pair the firmware runs with 4 channels in fsk mode (IDs 1, 2, 21, 30, paper
framing, 20 symbols/s), one unmodulated illumination channel and one 1 kHz tone, for 1.5 s of
simulated time. Per channel: IES percent flicker and flicker index of the light waveform (LED light
proportional to the pin level), raw and after a 10 ms moving average (the eye's integration at the
~100 Hz fusion limit), beside the paper's claims ("flickering point minimised to 10 %", "flickering
index of 90 %" from a phone app). Also the timing numbers of each run (frequency error, symbol
timing error, ISR load, simulation speed).

    python scripts/rig_flicker_figure.py   -> docs/figures/rig_flicker.png, docs/figures/rig_flicker.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's occjax

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from occjax.protocol import LineCode  # noqa: E402
from occjax.rig import sim, waveform  # noqa: E402

PAIRS = [(1000, 2000), (1500, 3000), (2000, 3000), (2000, 4000), (2500, 5000), (3000, 6000), (4000, 8000)]
IDS = [1, 2, 21, 30]
OUT = Path(__file__).resolve().parents[1] / "docs" / "figures"


def run_pair(f0: float, f1: float, seconds: float) -> dict:
    cmds = ["SET 4 mode=on", "SET 5 mode=off", f"SET ALL f0={f0:g} f1={f1:g} rate=20"]
    cmds += [f"SET {k} mode=fsk framing=paper id={i}" for k, i in enumerate(IDS)]
    cmds += ["SET 5 mode=tone f0=1000"]
    steps = ["wait 0.005"] + [f"send {c}" for c in cmds]
    steps += ["send START", f"wait {seconds}", "send STATUS?"]
    res = sim.run_script(steps)
    for c in cmds:
        ans = res.answer_to(c)[1]
        if not ans.startswith("OK"):
            return {"f0_hz": f0, "f1_hz": f1, "rejected": f"{c!r} -> {ans!r}"}
    ch = waveform.split_edges(res.edges, sim.F_CPU)
    t_start = res.answer_to("START")[0] / sim.F_CPU
    t0 = ch[sim.LED_PINS[0]][0][0]
    t_end = t0 + seconds - 0.05
    code = LineCode(f0, f1, 20.0)
    out = {"f0_hz": f0, "f1_hz": f1, "channels": {}, "status": res.answer_to("STATUS?")[1]}
    n = int((t_end - t0) * 20)
    worst_f = worst_b = 0.0
    for k in range(6):
        t, lv = ch.get(sim.LED_PINS[k], (np.zeros(0), np.zeros(0, np.int8)))
        if k == 4:  # illumination channel: constant light once started
            t, lv = np.array([t_start - 1.0, t_start]), np.array([0, 1], np.int8)
        fl = waveform.flicker(t, lv, t0 + 0.01, t_end)
        entry = {
            "mode": "fsk" if k < 4 else ("on" if k == 4 else "tone 1000 Hz"),
            "percent_flicker_raw": fl.percent_flicker_raw,
            "flicker_index_raw": fl.flicker_index_raw,
            "percent_flicker_10ms": fl.percent_flicker_smoothed,
            "flicker_index_10ms": fl.flicker_index_smoothed,
            "duty": fl.duty,
        }
        if k < 4:
            a = waveform.analyse_fsk(t, lv, code, n, led_id=IDS[k])
            entry["decoded_id"] = a.decode.led_id
            entry["exact"] = a.exact
            worst_f = max(worst_f, float(np.nanmax(np.abs(a.freq_rel_err))))
            worst_b = max(worst_b, float(np.nanmax(np.abs(a.boundary_err_s))))
        out["channels"][k] = entry
    bt, bl = ch[sim.BUSY_PIN]
    out["max_freq_rel_err"] = worst_f
    out["max_symbol_boundary_err_s"] = worst_b
    out["isr_load"] = waveform.busy_fraction(bt, bl, t0, t_end)
    out["sim_speed_x_realtime"] = res.summary["speed_x_realtime"]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=1.5)
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args()
    missing = sim.missing_tools()
    if missing:
        raise SystemExit("needs " + ", ".join(missing))
    sim.build("all")
    runs = [run_pair(f0, f1, args.seconds) for f0, f1 in PAIRS]
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "rig_flicker.json").write_text(json.dumps({"pairs": runs}, indent=1) + "\n")

    done = [r for r in runs if "rejected" not in r]
    rejected = [r for r in runs if "rejected" in r]
    labels = [f"{r['f0_hz'] / 1000:g}/{r['f1_hz'] / 1000:g}" for r in done]
    x = np.arange(len(done))
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    w = 0.13
    names = [f"fsk ID {i}" for i in IDS] + ["illumination", "tone 1 kHz"]
    for k in range(6):
        pf = [r["channels"][k]["percent_flicker_10ms"] for r in done]
        fi = [r["channels"][k]["flicker_index_10ms"] for r in done]
        ax[0].bar(x + (k - 2.5) * w, pf, w, label=names[k])
        ax[1].bar(x + (k - 2.5) * w, fi, w, label=names[k])
    raw_pf = done[0]["channels"][0]["percent_flicker_raw"]
    raw_fi = done[0]["channels"][0]["flicker_index_raw"]
    ax[0].axhline(10, color="k", ls="--", lw=1)
    ax[0].text(-0.45, 10.4, 'paper: "flickering point minimized to 10%" (2/4 kHz)', fontsize=8)
    ax[0].set_ylabel("percent flicker of 10 ms-averaged light [%]")
    ax[0].set_title(f"percent flicker (raw waveform: {raw_pf:.0f}% at every pair)", fontsize=10)
    ax[1].set_ylabel("flicker index of 10 ms-averaged light")
    ax[1].set_title(f"flicker index (raw waveform: {raw_fi:.3f} = 1 - duty)", fontsize=10)
    ax[1].text(
        -0.45,
        ax[1].get_ylim()[1] * 0.9,
        'paper: "flickering index of 90%" (VISO phone app score,\n'
        "not the IES index; IES index of a 50% square wave is 0.5)",
        fontsize=8,
    )
    for a in ax:
        a.set_xticks(x, labels)
        a.set_xlabel("subcarriers f0/f1 [kHz], 20 symbols/s")
    ax[0].legend(fontsize=7, ncol=2)
    if rejected:
        note = ", ".join(f"{r['f0_hz'] / 1000:g}/{r['f1_hz'] / 1000:g}" for r in rejected)
        fig.text(
            0.5,
            0.01,
            f"not run: {note} kHz (with 4 fsk + 1 kHz tone channels the firmware refuses: ERR load)",
            ha="center",
            fontsize=8,
        )
    fig.suptitle("Rig LED flicker from simulated firmware edges (ATmega328P under simavr)", fontsize=11)
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    fig.savefig(args.out / "rig_flicker.png", dpi=120)
    for r in rejected:
        print(f"{r['f0_hz']:g}/{r['f1_hz']:g} Hz: {r['rejected']}")
    for r in done:
        print(
            f"{r['f0_hz']:g}/{r['f1_hz']:g} Hz: PF10ms "
            + " ".join(f"{r['channels'][k]['percent_flicker_10ms']:.2f}" for k in range(6))
            + f"  freq_err {r['max_freq_rel_err']:.1e} boundary_err {r['max_symbol_boundary_err_s'] * 1e6:.2f} us"
            f"  isr_load {r['isr_load']:.2f} speed {r['sim_speed_x_realtime']:.2f}x"
        )


if __name__ == "__main__":
    main()

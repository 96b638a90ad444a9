"""Acceptance measurements of the rig firmware (prints them and writes docs/figures/rig_measurements.json).

* host tier: bounded fuzz of the command parser (counts of bytes, lines, OK/ERR answers, violations)
* firmware tier under simavr, paper configuration (4 fsk channels 2/4 kHz at 20 symbols/s, IDs
  1-4, one illumination channel, one 1 kHz tone) for 3 s: per-symbol subcarrier frequency error,
  symbol boundary timing error, half-period deviation, decoded IDs, scheduler CPU load, and the
  simulation speed against real time; the same with the LEDs stopped (MCU asleep) for comparison
* UART junk (binary, overlong, invalid) at line rate while emitting: answers and timing

    python scripts/rig_measure.py [--seconds 3]
"""

from __future__ import annotations

import argparse
import json
import random
import re
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's occjax

import numpy as np  # noqa: E402

from occjax.protocol import LineCode  # noqa: E402
from occjax.rig import sim, waveform  # noqa: E402

OUT = Path(__file__).resolve().parents[1] / "docs" / "figures" / "rig_measurements.json"


def fsk_stats(res, seconds, ids, code):
    ch = waveform.split_edges(res.edges, sim.F_CPU)
    out = {"channels": []}
    for k, led_id in enumerate(ids):
        t, lv = ch[sim.LED_PINS[k]]
        n = int((seconds - 0.02) * code.symbol_rate_hz)
        a = waveform.analyse_fsk(t, lv, code, n, led_id=led_id)
        out["channels"].append(
            {
                "id": led_id,
                "decoded": a.decode.led_id,
                "exact_packets": a.exact,
                "symbols": n,
                "max_abs_freq_rel_err": float(np.nanmax(np.abs(a.freq_rel_err))),
                "rms_freq_rel_err": float(np.sqrt(np.nanmean(a.freq_rel_err**2))),
                "max_abs_boundary_err_s": float(np.nanmax(np.abs(a.boundary_err_s))),
                "max_half_period_dev_s": float(a.half_period_rel_dev / (2 * code.f1_hz)),
                "duty": a.duty,
            }
        )
    t0 = ch[sim.LED_PINS[0]][0][0]
    bt, bl = ch[sim.BUSY_PIN]
    out["isr_load"] = waveform.busy_fraction(bt, bl, t0, t0 + seconds - 0.02)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--fuzz-iters", type=int, default=1_000_000)
    args = ap.parse_args()
    sim.build("all")
    result = {}

    fz = subprocess.run(
        [str(sim.BUILD_DIR / "host" / "fuzz_cmd"), str(args.fuzz_iters), "7"],
        capture_output=True,
        text=True,
        check=True,
    )
    result["host_fuzz"] = {k: int(v) for k, v in (kv.split("=") for kv in fz.stdout.split(":", 1)[1].split())}

    code = LineCode()
    res = sim.run_script(["wait 0.005", "send START", f"wait {args.seconds}", "send STATUS?"])
    paper = fsk_stats(res, args.seconds, [1, 2, 3, 4], code)
    paper["status"] = res.answer_to("STATUS?")[1]
    paper["sim"] = res.summary
    result["paper_config"] = paper

    idle = sim.run_script(["wait 0.005", f"wait {args.seconds}", "send STATUS?"], edges=False)
    result["idle_sim"] = idle.summary

    rng = random.Random(3)
    junk = []
    for k in range(400):
        if k % 3 == 0:
            b = (
                bytes(rng.randrange(1, 256) for _ in range(rng.randrange(1, 80)))
                .replace(b"\n", b"\0")
                .replace(b"\r", b"\0")
                + b"\0"
            )
        elif k % 3 == 1:
            b = b"X" * rng.randrange(100, 300)
        else:
            b = b"SET 9 id=1"
        junk.append(b + b"\n")
    steps = ["wait 0.005", "send START", "wait 0.02"]
    for line in junk:
        steps += ["raw " + line.hex(), f"wait {len(line) / 11000 + 0.001:.4f}"]
    steps += ["wait 0.1", "send STATUS?"]
    fres = sim.run_script(steps)
    seconds = (fres.sent_cycle("STATUS?") - fres.answer_to("START")[0]) / sim.F_CPU
    answers = fres.answers()
    result["uart_fuzz"] = {
        "lines": len(junk),
        "bytes": sum(map(len, junk)),
        "err_answers": sum(a.startswith("ERR") for a in answers),
        "status": fres.answer_to("STATUS?")[1],
        "timing": fsk_stats(fres, seconds - 0.01, [1, 2, 3, 4], code),
        "sim": fres.summary,
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(result, indent=1) + "\n")

    c = paper["channels"]
    ps, idle = paper["sim"], result["idle_sim"]
    f_err = max(x["max_abs_freq_rel_err"] for x in c)
    f_rms = max(x["rms_freq_rel_err"] for x in c)
    print(f"host fuzz: {result['host_fuzz']}")
    print(f"paper config, {args.seconds:g} s: IDs decoded {[x['decoded'] for x in c]}")
    print(f"  exact packet streams {[x['exact_packets'] for x in c]}")
    print(f"  max |freq err| {f_err:.2e} (rms {f_rms:.1e})")
    print(
        f"  max |symbol boundary err| {max(x['max_abs_boundary_err_s'] for x in c) * 1e6:.3f} us,"
        f" max half-period deviation {max(x['max_half_period_dev_s'] for x in c) * 1e6:.3f} us"
    )
    print(
        f"  ISR load {paper['isr_load']:.3f}; sim speed {ps['speed_x_realtime']:.2f}x real time (wall clock),"
        f" {ps['speed_x_realtime_cpu']:.2f}x per CPU second; idle MCU {idle['speed_x_realtime']:.2f}x /"
        f" {idle['speed_x_realtime_cpu']:.2f}x"
    )
    uf = result["uart_fuzz"]
    late = re.search(r"late_edges=(\d+)", uf["status"]).group(1)
    print(
        f"uart fuzz: {uf['lines']} lines / {uf['bytes']} bytes -> {uf['err_answers']} ERR; late_edges={late}; "
        f"max |freq err| {max(x['max_abs_freq_rel_err'] for x in uf['timing']['channels']):.1e}"
    )


if __name__ == "__main__":
    main()

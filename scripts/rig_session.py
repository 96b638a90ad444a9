"""A rig session: set IDs across channels, sweep subcarrier pairs and symbol rates, log it all.

    python scripts/rig_session.py --port /dev/ttyUSB0 --ids 3 12 21 30 --framing robust \
        --pairs 2000:4000,1500:3000 --rates 10,20,30 --dwell 10 --log session.jsonl
    python scripts/rig_session.py --sim ...      # against the firmware under simavr (pty bridge)

The log (JSON lines) says which IDs, frequencies and rates were on when (host Unix time, rig
epoch); keep it next to the recordings captured meanwhile (scripts/rig_capture.py).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's occjax

from occjax.rig import Rig, sim  # noqa: E402
from occjax.rig.session import RigLog, parse_pairs, set_ids, snapshot, sweep  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--port", help="serial port / pty / socket://host:port")
    src.add_argument("--sim", action="store_true", help="run the firmware under simavr behind a pty")
    ap.add_argument("--boot-wait", type=float, default=0.0, help="seconds after opening (Arduino: 2)")
    ap.add_argument("--ids", type=int, nargs="+", default=[1, 2, 3, 4])
    ap.add_argument("--framing", choices=("paper", "robust"), default="paper")
    ap.add_argument("--pairs", default="", help="F0:F1 pairs in Hz, comma separated")
    ap.add_argument("--rates", default="", help="symbol rates in Hz, comma separated")
    ap.add_argument("--dwell", type=float, default=5.0, help="seconds per sweep step")
    ap.add_argument("--log", default="rig_session.jsonl")
    args = ap.parse_args(argv)

    proc = None
    port = args.port
    if args.sim:
        sim.build("all")
        proc = sim.spawn_sim(speed=1.0)
        port = proc.port
    log = RigLog(args.log)
    try:
        with Rig(port, boot_wait=args.boot_wait, timeout=2.0, log=log) as rig:
            log.add("session_start", port=port, version=vars(rig.version()))
            snapshot(rig, log, "before")
            for c in set_ids(rig, args.ids, log, framing=args.framing):
                print(f"channel {c.channel} ({c.pin}): ID {c.id} {c.framing} {c.f0_hz:g}/{c.f1_hz:g} Hz")
            if args.pairs:
                for e in sweep(rig, parse_pairs(args.pairs), args.dwell, log):
                    print(f"epoch {e['epoch']}: {e['step']}")
            if args.rates:
                for e in sweep(rig, [{"rate_hz": float(r)} for r in args.rates.split(",")], args.dwell, log):
                    print(f"epoch {e['epoch']}: {e['step']}")
            snapshot(rig, log, "after")
    finally:
        log.close()
        if proc is not None:
            proc.close()
    print(f"log: {args.log}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

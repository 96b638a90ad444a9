"""``occjax rig``: drive the LED test rig over its serial port (docs/rig-protocol.md).

occjax rig --port /dev/ttyUSB0 status
occjax rig --port /dev/ttyUSB0 ids 3 12 21 30 --framing robust --start
occjax rig --port /dev/ttyUSB0 sweep-freq --pairs 2000:4000,1500:3000 --dwell 5 --log rig.jsonl
occjax rig --port /dev/ttyUSB0 capture --camera 0 --frames 300 --out rec/ --led 0:0,0,2.5 ...
occjax rig sim            # the firmware under simavr behind a pty; prints the port to use
"""

from __future__ import annotations

import argparse
import json
import sys
import time


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "rig",
        help="drive the LED test rig (firmware/) over serial",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--port", help="serial port: device, pty path, socket://host:port, loop://")
    p.add_argument("--baud", type=int, default=115200, help="baud rate (the firmware: 115200)")
    p.add_argument("--timeout", type=float, default=1.0, help="seconds per answer (default 1)")
    p.add_argument("--retries", type=int, default=2, help="extra attempts after a timeout or a lost port")
    p.add_argument(
        "--boot-wait", type=float, default=0.0, help="seconds to wait after opening (an Arduino resets on open: use 2)"
    )
    sub = p.add_subparsers(dest="rig_action", metavar="ACTION")
    sub.add_parser("version", help="firmware version")
    sub.add_parser("status", help="running state, counters, EEPROM state")
    g = sub.add_parser("get", help="channel configuration(s)")
    g.add_argument("channels", nargs="*", type=int, help="channel numbers (default: all)")
    s = sub.add_parser("set", help="set fields of a channel: set 0 mode=fsk id=5 framing=robust f0=2000")
    s.add_argument("channel", help="channel number or 'all'")
    s.add_argument(
        "fields", nargs="+", metavar="KEY=VALUE", help="mode, id, bits, framing, f0, f1, rate (docs/rig-protocol.md)"
    )
    i = sub.add_parser("ids", help="IDs of channels 0..n-1 (fsk mode); every ID is checked before any channel changes")
    i.add_argument("ids", nargs="+", type=int, help="one ID per channel, from channel 0")
    i.add_argument("--framing", choices=("paper", "robust"), help="line code framing of these channels")
    i.add_argument("--bits", type=int, help="ID bits of these channels (1..16; default: keep)")
    i.add_argument("--start", action="store_true", help="start emitting afterwards")
    for name in ("start", "stop", "save", "load", "defaults"):
        sub.add_parser(name, help=f"{name.upper()} command")
    a = sub.add_parser("autostart", help="start emitting at power-up (after save)")
    a.add_argument("on", type=int, choices=(0, 1), help="1: start at power-up, 0: stay off")
    for name, hlp in (("sweep-freq", "step through subcarrier pairs"), ("sweep-rate", "step through symbol rates")):
        w = sub.add_parser(name, help=hlp)
        if name == "sweep-freq":
            w.add_argument("--pairs", required=True, help="F0:F1 pairs in Hz, e.g. 2000:4000,1500:3000")
        else:
            w.add_argument("--rates", required=True, help="symbol rates in Hz, e.g. 10,20,30")
        w.add_argument("--channel", default="all", help="channel number or 'all' (default)")
        w.add_argument("--dwell", type=float, default=5.0, help="seconds per step")
        w.add_argument("--log", help="append the rig log (JSON lines) here")
    c = sub.add_parser("capture", help="capture a recording from a camera while the rig runs")
    c.add_argument("--camera", required=True, help="device index, path, URL or video file")
    c.add_argument("--out", required=True, help="recording directory to create")
    c.add_argument("--frames", type=int, required=True, help="number of frames to capture")
    c.add_argument(
        "--led",
        action="append",
        required=True,
        metavar="CH:X,Y,Z[:DIAM]",
        help="world position (m) of a channel's LED; repeat per LED",
    )
    c.add_argument("--exposure", type=float, help="camera exposure value (backend units), manual mode")
    c.add_argument("--exposure-s", type=float, help="exposure time to record (s)")
    c.add_argument("--fps", type=float, help="frame rate to request and record")
    c.add_argument("--width", type=int, help="frame width to request (px)")
    c.add_argument("--height", type=int, help="frame height to request (px)")
    c.add_argument("--fx", type=float, help="focal length to record (px; from a calibration)")
    c.add_argument("--fy", type=float, help="vertical focal length (px; default fx)")
    c.add_argument("--cx", type=float, help="principal point x (px)")
    c.add_argument("--cy", type=float, help="principal point y (px)")
    c.add_argument("--row-time-s", type=float, help="rolling-shutter line time to record (s)")
    c.add_argument("--grayscale", action="store_true", help="store single-channel frames")
    c.add_argument("--no-start", action="store_true", help="do not (re)start the rig")
    c.add_argument("--overwrite", action="store_true", help="replace an existing --out folder")
    m = sub.add_parser("sim", help="run the firmware under simavr behind a pty and print the port")
    m.add_argument("--speed", type=float, default=1.0, help="x real time (default 1)")
    m.add_argument("--edges", help="record LED edges to this file")
    m.add_argument("--duration", type=float, help="stop after this many seconds (default: until Ctrl-C)")
    p.set_defaults(func=run)


def _print(obj) -> None:
    print(json.dumps(obj, indent=None, default=str))


def run(args) -> int:
    from occjax.rig import Rig, RigError

    if args.rig_action is None:
        print("occjax rig: give an ACTION (see occjax rig --help)", file=sys.stderr)
        return 2
    if args.rig_action == "sim":
        return _sim(args)
    if not args.port:
        print("occjax rig: --port is required", file=sys.stderr)
        return 2
    if args.rig_action == "capture":
        from occjax.cli import refuse_existing

        refuse_existing(args.out, args.overwrite)  # before the rig and the camera are opened
    try:
        with Rig(
            args.port, baudrate=args.baud, timeout=args.timeout, retries=args.retries, boot_wait=args.boot_wait
        ) as rig:
            return _action(rig, args)
    except RigError as exc:
        print(f"occjax rig: error: {exc}", file=sys.stderr)
        return 1


def _action(rig, args) -> int:
    import dataclasses

    from occjax.rig import session

    act = args.rig_action
    if act == "version":
        _print(dataclasses.asdict(rig.version()))
    elif act == "status":
        _print(rig.status().raw)
    elif act == "get":
        chans = [rig.get(c) for c in args.channels] if args.channels else rig.channels()
        for c in chans:
            _print(c.as_dict())
    elif act == "set":
        fields = {}
        for kv in args.fields:
            if "=" not in kv:
                raise ValueError(f"expected KEY=VALUE, got {kv!r}")
            k, v = kv.split("=", 1)
            fields[k] = v if k in ("mode", "framing") else float(v)
        _print(rig.set(args.channel, **fields).as_dict())
    elif act == "ids":
        log = session.RigLog()
        for c in session.set_ids(rig, args.ids, log, framing=args.framing, bits=args.bits, start=args.start):
            _print(c.as_dict())
    elif act in ("start", "stop", "save", "load", "defaults"):
        r = getattr(rig, act)()
        _print({"ok": act, **({"epoch": r} if act == "start" else {})})
    elif act == "autostart":
        rig.autostart(bool(args.on))
        _print({"ok": "autostart", "on": args.on})
    elif act in ("sweep-freq", "sweep-rate"):
        log = session.RigLog(args.log)
        steps = (
            session.parse_pairs(args.pairs)
            if act == "sweep-freq"
            else [{"rate_hz": float(r)} for r in args.rates.split(",")]
        )
        session.snapshot(rig, log, "before")
        for e in session.sweep(rig, steps, args.dwell, log, channel=args.channel):
            _print(e)
        log.close()
    elif act == "capture":
        from occjax.rig.capture import LedPlacement, capture_recording

        intr = {k: getattr(args, k) for k in ("fx", "fy", "cx", "cy") if getattr(args, k) is not None}
        path = capture_recording(
            args.out,
            camera=args.camera,
            n_frames=args.frames,
            placements=[LedPlacement.parse(t) for t in args.led],
            rig=rig,
            start_rig=not args.no_start,
            exposure=args.exposure,
            exposure_s=args.exposure_s,
            fps=args.fps,
            width=args.width,
            height=args.height,
            intrinsics=intr or None,
            row_time_s=args.row_time_s,
            grayscale=args.grayscale,
            overwrite=args.overwrite,
        )
        _print({"recording": str(path)})
    return 0


def _sim(args) -> int:
    from occjax.rig import sim

    missing = sim.missing_tools()
    if missing:
        print("occjax rig sim: missing " + ", ".join(missing), file=sys.stderr)
        return 1
    sim.build("all")
    proc = sim.spawn_sim(speed=args.speed, edges=args.edges)
    print(proc.port, flush=True)
    t0 = time.monotonic()
    try:
        while proc.proc.poll() is None and (args.duration is None or time.monotonic() - t0 < args.duration):
            time.sleep(0.1)
    except KeyboardInterrupt:
        pass
    finally:
        proc.close()
    return 0

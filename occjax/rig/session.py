"""Rig sessions: set IDs across channels, sweep subcarrier pairs and symbol rates, with a log of
what was on when (one JSON object per event; times are host Unix seconds)."""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterable

from occjax.rig.driver import Rig


class RigLog:
    """Collects rig events; ``path`` (optional) gets them as JSON lines as they happen."""

    def __init__(self, path=None):
        self.entries: list[dict] = []
        self._f = open(path, "a") if path else None

    def __call__(self, entry: dict) -> None:
        self.add(entry.pop("event", "exchange"), **entry)

    def add(self, event: str, **fields) -> dict:
        e = {"t_unix_s": fields.pop("t_unix_s", time.time()), "event": event, **fields}
        self.entries.append(e)
        if self._f:
            self._f.write(json.dumps(e) + "\n")
            self._f.flush()
        return e

    def jsonl(self) -> str:
        return "".join(json.dumps(e) + "\n" for e in self.entries)

    def close(self) -> None:
        if self._f:
            self._f.close()
            self._f = None


def snapshot(rig: Rig, log: RigLog, event: str = "config") -> list:
    """Log the configuration of every channel (and the status); returns the channels."""
    chans = rig.channels()
    log.add(event, channels=[c.as_dict() for c in chans], status=rig.status().raw)
    return chans


def set_ids(rig: Rig, ids: list[int], log: RigLog, *, framing=None, bits=None, start=True) -> list:
    chans = rig.set_ids(ids, framing=framing, bits=bits)
    log.add("set_ids", ids=list(ids), channels=[c.as_dict() for c in chans])
    if start:
        log.add("start", epoch=rig.start())
    return chans


def sweep(
    rig: Rig,
    steps: Iterable[dict],
    dwell_s: float,
    log: RigLog,
    *,
    channel="all",
    sleep: Callable[[float], None] = time.sleep,
) -> list[dict]:
    """For each step (fields of Rig.set, e.g. {"f0_hz": 2000, "f1_hz": 4000} or {"rate_hz": 30})
    set it on ``channel`` (all channels by default), make sure the rig runs, and dwell. Each step
    is logged with the rig's epoch (the firmware restarts all channels in sync on a change)."""
    out = []
    running = rig.status().running
    for step in steps:
        cfg = rig.set(channel, **step)
        if not running:
            rig.start()
            running = True
        st = rig.status()
        e = log.add("sweep_step", channel=channel, step=dict(step), config=cfg.as_dict(), epoch=st.epoch)
        out.append(e)
        sleep(dwell_s)
    log.add("sweep_done", n_steps=len(out))
    return out


def parse_pairs(text: str) -> list[dict]:
    """``"2000:4000,1500:3000"`` -> [{"f0_hz": 2000.0, "f1_hz": 4000.0}, ...]"""
    out = []
    for item in text.split(","):
        try:
            f0, f1 = item.split(":")
            out.append({"f0_hz": float(f0), "f1_hz": float(f1)})
        except ValueError as exc:
            raise ValueError(f"bad frequency pair {item!r} (expected F0:F1 in Hz)") from exc
    return out

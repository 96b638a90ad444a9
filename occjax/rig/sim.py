"""Build and run the rig firmware: the AVR image under the simavr harness, or the host build.

``build()`` runs ``make -C firmware`` (into ``firmware/build``, serialised by a lock file so
parallel test workers share one build). ``run_script()`` runs a deterministic scripted session in
simulated time and returns the UART transcript and the LED edges; ``spawn_sim()`` and
``spawn_host()`` start the simulated MCU / the host build of the core behind a fresh pty, for the
pyserial driver (``Rig(proc.port)``).
"""

from __future__ import annotations

import dataclasses
import fcntl
import json
import os
import pty
import shutil
import subprocess
import tempfile
import termios
import tty
from pathlib import Path

import numpy as np

FIRMWARE_DIR = Path(__file__).resolve().parents[2] / "firmware"
BUILD_DIR = FIRMWARE_DIR / "build"
ELF = BUILD_DIR / "avr" / "rig.elf"
SIM = BUILD_DIR / "sim" / "rig_sim"
HOST = BUILD_DIR / "host" / "rig_host"
F_CPU = 16_000_000
EDGE_DTYPE = np.dtype([("cycle", "<u8"), ("pin", "u1"), ("level", "u1")])
LED_PINS = (2, 3, 4, 5, 6, 7)  # PORTD bits of channels 0..5 (Arduino D2..D7)
BUSY_PIN = 13  # PB5: high while the scheduler ISR runs


class RigSimError(RuntimeError):
    """Building or running the firmware failed."""


def missing_tools() -> list[str]:
    """What the firmware tier needs and this machine lacks (empty when everything is there)."""
    missing = [t for t in ("make", "gcc", "avr-gcc", "avr-objcopy") if shutil.which(t) is None]
    if not Path("/usr/include/simavr/sim_avr.h").exists():
        missing.append("libsimavr-dev (/usr/include/simavr/sim_avr.h)")
    if not any(Path(d, "libsimavr.so").exists() or Path(d, "libsimavr.a").exists() for d in _lib_dirs()):
        missing.append("libsimavr")
    if not Path("/usr/include/libelf.h").exists() and not Path("/usr/include/gelf.h").exists():
        missing.append("libelf-dev")
    return missing


def _lib_dirs():
    return ["/usr/lib/x86_64-linux-gnu", "/usr/lib/aarch64-linux-gnu", "/usr/lib", "/usr/local/lib", "/usr/lib64"]


def build(target: str = "all", *, timeout: float = 300) -> None:
    """``make -C firmware TARGET`` under an exclusive lock; raises RigSimError with make's output."""
    BUILD_DIR.mkdir(parents=True, exist_ok=True)
    with open(BUILD_DIR / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        proc = subprocess.run(
            ["make", "-C", str(FIRMWARE_DIR), target], capture_output=True, text=True, timeout=timeout
        )
    if proc.returncode:
        raise RigSimError(f"make -C firmware {target} failed:\n{proc.stdout[-4000:]}\n{proc.stderr[-4000:]}")


@dataclasses.dataclass
class ScriptResult:
    """A scripted simavr session. transcript: (cycle, direction, text) with '>' sent, '<'
    received, '!' harness notes (TIMEOUT, RESET). edges: EDGE_DTYPE records."""

    transcript: list[tuple[int, str, str]]
    edges: np.ndarray
    summary: dict
    returncode: int

    def answers(self) -> list[str]:
        return [t for _, d, t in self.transcript if d == "<"]

    def answer_to(self, command: str, nth: int = 0) -> tuple[int, str]:
        """(cycle, text) of the line received after the nth sending of ``command``."""
        seen = -1
        for k, (_, d, t) in enumerate(self.transcript):
            if d == ">" and t == command:
                seen += 1
                if seen == nth:
                    for c2, d2, t2 in self.transcript[k + 1 :]:
                        if d2 == "<":
                            return c2, t2
                        if d2 == ">":
                            break
                    raise AssertionError(f"no answer to {command!r}: {self.transcript[k : k + 3]}")
        raise AssertionError(f"{command!r} was not sent")

    def sent_cycle(self, command: str, nth: int = 0) -> int:
        return [c for c, d, t in self.transcript if d == ">" and t == command][nth]


def run_script(
    steps: list[str],
    *,
    edges: bool = True,
    eeprom_in: Path | None = None,
    eeprom_out: Path | None = None,
    max_time: float | None = None,
    timeout: float = 120,
) -> ScriptResult:
    """Run the firmware under the harness with a script (see firmware/sim/rig_sim.c):
    ``send TEXT``, ``raw HEX``, ``wait SECONDS``, ``reset``."""
    with tempfile.TemporaryDirectory(prefix="rig_sim_") as tmp:
        tmp = Path(tmp)
        (tmp / "script.txt").write_text("\n".join(steps) + "\n")
        cmd = [str(SIM), str(ELF), "--script", str(tmp / "script.txt"), "--log", str(tmp / "log.txt")]
        cmd += ["--summary", str(tmp / "summary.json")]
        if edges:
            cmd += ["--edges", str(tmp / "edges.bin")]
        if eeprom_in is not None:
            cmd += ["--eeprom-in", str(eeprom_in)]
        if eeprom_out is not None:
            cmd += ["--eeprom-out", str(eeprom_out)]
        if max_time is not None:
            cmd += ["--max-time", str(max_time)]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
        if proc.returncode not in (0,):
            raise RigSimError(f"rig_sim exited {proc.returncode}: {proc.stderr[-2000:]}")
        transcript = []
        for raw in (tmp / "log.txt").read_text(errors="replace").splitlines():
            cyc, d, *rest = raw.split(" ", 2)
            transcript.append((int(cyc), d, rest[0] if rest else ""))
        e = np.fromfile(tmp / "edges.bin", dtype=EDGE_DTYPE) if edges else np.zeros(0, EDGE_DTYPE)
        summary = json.loads((tmp / "summary.json").read_text())
    return ScriptResult(transcript, e, summary, proc.returncode)


class PtyProcess:
    """A child process whose stdin/stdout is the master side of a fresh pty; ``port`` is the
    slave path to open with pyserial. The slave stays open here too, so a client may close and
    reopen the port (reconnect) without the child seeing a hang-up."""

    def __init__(self, argv: list[str]):
        self.master, self._slave = pty.openpty()
        tty.setraw(self._slave, termios.TCSANOW)
        tty.setraw(self.master, termios.TCSANOW)
        self.port = os.ttyname(self._slave)
        self.proc = subprocess.Popen(argv, stdin=self.master, stdout=self.master, stderr=subprocess.PIPE)

    def close(self, timeout: float = 5.0) -> int:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout)
        for fd in (self.master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass
        if self.proc.stderr:
            self.proc.stderr.close()
        return self.proc.returncode

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def spawn_sim(
    *, speed: float = 1.0, edges: Path | None = None, eeprom_in: Path | None = None, summary: Path | None = None
) -> PtyProcess:
    """The simulated MCU behind a pty, paced at ``speed`` x real time."""
    argv = [str(SIM), str(ELF), "--stdio", "--speed", str(speed)]
    if edges is not None:
        argv += ["--edges", str(edges)]
    if eeprom_in is not None:
        argv += ["--eeprom-in", str(eeprom_in)]
    if summary is not None:
        argv += ["--summary", str(summary)]
    return PtyProcess(argv)


def spawn_host(*, eeprom: Path | None = None) -> PtyProcess:
    """The host build of the firmware core (protocol only, no LEDs) behind a pty."""
    argv = [str(HOST)] + (["--eeprom", str(eeprom)] if eeprom is not None else [])
    return PtyProcess(argv)

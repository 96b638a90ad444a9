"""pyserial driver for the rig's line protocol (docs/rig-protocol.md).

Every command is one line; the rig answers one line, ``OK ...`` or ``ERR <reason>``. The driver is
query driven (it never waits for a boot banner): on open it terminates any partial line, drains
stale input and pings. Commands are matched to their answers by keyword, so a late answer to an
earlier, timed-out command is never taken for the current one. Timeouts are retried (every
command of the protocol is idempotent) and a lost port is reopened.

    with Rig("/dev/ttyUSB0") as rig:            # or "socket://host:port", "loop://", a pty path
        rig.set(0, mode="fsk", id=5, framing="robust")
        rig.start()
        print(rig.status())
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from typing import Any

import serial

from occjax.protocol import LineCode

MODES = ("off", "on", "tone", "fsk")
FRAMINGS = ("paper", "robust")
LINE_MAX = 96  # longest command line the rig accepts (characters before the terminator)
RX_BUFFER = 128  # the rig's receive buffer (firmware/core/rig_rx.h): the pipelining credit


class RigError(Exception):
    """Base class of rig errors."""


class RigTimeout(RigError):
    """No (matching) answer within the timeout, after all retries."""


class RigProtocolError(RigError):
    """An answer that does not follow the protocol."""


class RigCommandError(RigError):
    """The rig answered ``ERR <reason>``."""

    def __init__(self, command: str, reason: str):
        super().__init__(f"rig refused {command!r}: {reason}")
        self.command = command
        self.reason = reason


def _fields(text: str) -> dict[str, str]:
    out = {}
    for tok in text.split():
        if "=" in tok:
            k, v = tok.split("=", 1)
            out[k] = v
    return out


@dataclasses.dataclass(frozen=True)
class ChannelConfig:
    """One LED channel as the rig reports it (``GET`` / ``SET`` answers)."""

    channel: int
    mode: str
    id: int
    bits: int
    framing: str
    f0_hz: float
    f1_hz: float
    rate_hz: float
    pin: str | None = None

    @classmethod
    def parse(cls, payload: str) -> ChannelConfig:
        """From ``CH 0 pin=D2 mode=fsk id=1 ...`` (an OK payload)."""
        parts = payload.split()
        if len(parts) < 2 or parts[0] != "CH":
            raise RigProtocolError(f"expected 'CH <n> ...', got {payload!r}")
        f = _fields(payload)
        try:
            return cls(
                channel=int(parts[1]),
                mode=f["mode"],
                id=int(f["id"]),
                bits=int(f["bits"]),
                framing=f["framing"],
                f0_hz=float(f["f0"]),
                f1_hz=float(f["f1"]),
                rate_hz=float(f["rate"]),
                pin=f.get("pin"),
            )
        except (KeyError, ValueError) as exc:
            raise RigProtocolError(f"bad channel line {payload!r}: {exc}") from exc

    def line_code(self) -> LineCode:
        """The occjax line code this channel transmits (fsk mode)."""
        return LineCode(
            f0_hz=self.f0_hz, f1_hz=self.f1_hz, symbol_rate_hz=self.rate_hz, id_bits=self.bits, framing=self.framing
        )

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class Status:
    running: bool
    epoch: int
    uptime_ms: int
    cmds: int
    errs: int
    edge_rate: int
    load_pct: int
    max_load_pct: int
    autostart: bool
    boot_eeprom: str
    stack_free: int | None
    raw: dict

    @classmethod
    def parse(cls, payload: str) -> Status:
        f = _fields(payload)
        try:
            return cls(
                running=f["running"] == "1",
                epoch=int(f["epoch"]),
                uptime_ms=int(f["uptime_ms"]),
                cmds=int(f["cmds"]),
                errs=int(f["errs"]),
                edge_rate=int(f["edge_rate"]),
                load_pct=int(f["load_pct"]),
                max_load_pct=int(f["max_load_pct"]),
                autostart=f["autostart"] == "1",
                boot_eeprom=f["boot_eeprom"],
                stack_free=int(f["stack_free"]) if "stack_free" in f else None,
                raw=f,
            )
        except (KeyError, ValueError) as exc:
            raise RigProtocolError(f"bad status line {payload!r}: {exc}") from exc


@dataclasses.dataclass(frozen=True)
class Version:
    firmware: str
    proto: int
    mcu: str
    f_cpu: int
    tick_hz: int
    channels: int

    @classmethod
    def parse(cls, payload: str) -> Version:
        f = _fields(payload)
        try:
            return cls(f["fw"], int(f["proto"]), f["mcu"], int(f["f_cpu"]), int(f["tick_hz"]), int(f["channels"]))
        except (KeyError, ValueError) as exc:
            raise RigProtocolError(f"bad version line {payload!r}: {exc}") from exc


def _format_value(key: str, value: Any) -> str:
    if key in ("mode", "framing"):
        value = str(value).lower()
        allowed = MODES if key == "mode" else FRAMINGS
        if value not in allowed:
            raise ValueError(f"{key} must be one of {allowed}, got {value!r}")
        return value
    if key in ("id", "bits"):
        if int(value) != value or value < 0:
            raise ValueError(f"{key} must be a non-negative integer, got {value!r}")
        return str(int(value))
    v = float(value)
    if not v >= 0:
        raise ValueError(f"{key} must be a non-negative number, got {value!r}")
    s = f"{v:.3f}".rstrip("0").rstrip(".")
    if abs(float(s) - v) > 1e-9 * max(1.0, v):
        raise ValueError(f"{key}={value!r} has more than 3 decimals (the rig resolves 0.001 Hz)")
    return s


_KEYS = {"mode": "mode", "id": "id", "bits": "bits", "framing": "framing"}
_KEYS.update({"f0_hz": "f0", "f1_hz": "f1", "rate_hz": "rate", "f0": "f0", "f1": "f1", "rate": "rate"})


class Rig:
    """Driver of one rig on a serial port (anything ``serial.serial_for_url`` opens).

    port: device path, pty path, ``socket://host:port`` or ``loop://``.
    timeout: seconds to wait for each answer; retries: extra attempts after a timeout or a lost port.
    boot_wait: seconds to wait after opening (an Arduino resets when the port opens: ~2 s).
    log: optional callable(entry: dict) receiving every exchange (the rig log of a session).
    """

    def __init__(
        self,
        port: str,
        *,
        baudrate: int = 115200,
        timeout: float = 1.0,
        retries: int = 2,
        boot_wait: float = 0.0,
        log: Callable[[dict], None] | None = None,
        serial_factory: Callable[..., Any] = serial.serial_for_url,
        open_now: bool = True,
    ):
        self.port = port
        self.baudrate = baudrate
        self.timeout = float(timeout)
        self.retries = int(retries)
        self.boot_wait = float(boot_wait)
        self.log = log
        self._factory = serial_factory
        self._ser = None
        self._buf = b""
        self.reconnects = 0
        if open_now:
            self.open()

    # -- connection -------------------------------------------------------------------------
    def open(self) -> None:
        try:
            self._ser = self._factory(self.port, baudrate=self.baudrate, timeout=0.05, write_timeout=self.timeout)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise RigError(f"cannot open rig port {self.port!r}: {exc}") from exc
        if self.boot_wait:
            time.sleep(self.boot_wait)
        self._resync()
        self.ping()

    def close(self) -> None:
        if self._ser is not None:
            try:
                self._ser.close()
            except (serial.SerialException, OSError, TypeError):
                pass
            finally:
                self._ser = None

    def reconnect(self) -> None:
        """Close and reopen the port (after a lost connection or a rig reset)."""
        self.close()
        self.reconnects += 1
        self.open()

    def __enter__(self) -> Rig:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def is_open(self) -> bool:
        return self._ser is not None

    def _resync(self) -> None:
        """End any partial line on the rig side and drop stale input."""
        self._ser.write(b"\n")
        self._ser.flush()
        time.sleep(0.02)
        self._drain()

    def _drain(self) -> None:
        self._buf = b""
        try:
            self._ser.reset_input_buffer()
        except (serial.SerialException, OSError, AttributeError):
            pass
        n = self._ser.in_waiting
        while n:
            self._ser.read(n)
            n = self._ser.in_waiting

    def _readline(self, deadline: float) -> str | None:
        while b"\n" not in self._buf:
            if time.monotonic() > deadline:
                return None
            chunk = self._ser.read(max(1, self._ser.in_waiting or 1))
            if chunk:
                self._buf += chunk
                if len(self._buf) > 65536:
                    raise RigProtocolError(f"{self.port}: no line end in 64 KiB of input (wrong baud rate?)")
        line, self._buf = self._buf.split(b"\n", 1)
        return line.decode("ascii", errors="replace").strip("\r")

    # -- commands ---------------------------------------------------------------------------
    def command(self, line: str, expect: str | None = None) -> str:
        """Send one command line; return the OK payload (text after ``OK ``).

        expect: keyword the OK payload must start with (answers that do not are stale and skipped).
        Raises RigCommandError on ``ERR``, RigTimeout when no answer came after all retries.
        """
        if "\n" in line or "\r" in line:
            raise ValueError("a command is one line")
        data = (line + "\n").encode("ascii")
        last: Exception | None = None
        for attempt in range(self.retries + 1):
            if self._ser is not None and not getattr(self._ser, "is_open", True):
                self._ser = None  # closed under us: treat as a lost port
            if self._ser is None:
                try:
                    self.reconnect()
                except RigError as exc:
                    last = exc
                    continue
            t_send = time.time()
            try:
                self._drain()
                self._ser.write(data)
                self._ser.flush()
                deadline = time.monotonic() + self.timeout
                while True:
                    answer = self._readline(deadline)
                    if answer is None:
                        last = RigTimeout(f"{self.port}: no answer to {line!r} within {self.timeout:g} s")
                        break
                    if answer.startswith("ERR "):
                        self._record(t_send, line, answer, attempt)
                        raise RigCommandError(line, answer[4:])
                    if answer.startswith("OK "):
                        payload = answer[3:]
                        if expect is None or payload.split(" ", 1)[0] == expect:
                            self._record(t_send, line, answer, attempt)
                            return payload
                    # anything else: echo, stale answer, noise -> keep reading
            except (serial.SerialException, OSError, TypeError) as exc:
                last = RigError(f"{self.port}: connection lost during {line!r}: {exc}")
                try:
                    self.close()
                except (serial.SerialException, OSError, TypeError):
                    self._ser = None
                continue
            if attempt < self.retries:
                try:
                    self._resync()
                except (serial.SerialException, OSError):
                    self.close()
        self._record(time.time(), line, f"<{type(last).__name__}: {last}>", self.retries)
        raise last if isinstance(last, RigError) else RigTimeout(str(last))

    def pipeline(self, lines: list[str], *, window: int = RX_BUFFER) -> list[str]:
        """Send many command lines without waiting for each answer; return the answer lines in
        order (``"OK ..."`` or ``"ERR ..."``, one per line: the protocol's guarantee).

        Credit flow control (docs/rig-protocol.md): at most ``window`` bytes of unanswered lines
        are outstanding, so they always fit the rig's receive buffer and none is lost to an
        overrun. No retries (commands may not be idempotent in sequence); a missing answer raises
        RigTimeout after the port is resynchronised."""
        if not 0 < window <= RX_BUFFER:
            raise ValueError(f"window must be in 1..{RX_BUFFER} bytes, got {window}")
        data = []
        for line in lines:
            if "\n" in line or "\r" in line or not line.strip():
                raise ValueError(f"a pipelined command is one non-blank line, got {line!r}")
            if len(line) > LINE_MAX or not line.isascii():
                raise ValueError(f"command {line!r}: at most {LINE_MAX} ASCII characters")
            data.append((line + "\n").encode("ascii"))
        if self._ser is None:
            self.reconnect()
        answers: list[str] = []
        outstanding: list[int] = []  # byte counts of the unanswered lines, oldest first
        sent = 0
        t_send = time.time()
        try:
            self._drain()
            while len(answers) < len(data):
                while sent < len(data) and sum(outstanding) + len(data[sent]) <= window:
                    self._ser.write(data[sent])
                    outstanding.append(len(data[sent]))
                    sent += 1
                self._ser.flush()
                answer = self._readline(time.monotonic() + self.timeout)
                if answer is None:
                    line = lines[len(answers)]
                    self._resync()
                    raise RigTimeout(f"{self.port}: no answer to pipelined {line!r} within {self.timeout:g} s")
                if not answer.startswith(("OK ", "ERR ")):
                    continue  # noise or an echo: not an answer
                self._record(t_send, lines[len(answers)], answer, 0)
                answers.append(answer)
                outstanding.pop(0)
        except (serial.SerialException, OSError, TypeError) as exc:
            self.close()
            raise RigError(f"{self.port}: connection lost during a pipeline of {len(lines)} commands: {exc}") from exc
        return answers

    def _record(self, t: float, command: str, answer: str, attempt: int) -> None:
        if self.log is not None:
            self.log({"t_unix_s": t, "command": command, "answer": answer, "attempt": attempt})

    def ping(self) -> None:
        self.command("PING", expect="PONG")

    def version(self) -> Version:
        return Version.parse(self.command("VERSION?", expect="VERSION"))

    def status(self) -> Status:
        return Status.parse(self.command("STATUS?", expect="STATUS"))

    def get(self, channel: int) -> ChannelConfig:
        return ChannelConfig.parse(self.command(f"GET {int(channel)}", expect="CH"))

    def channels(self) -> list[ChannelConfig]:
        return [self.get(i) for i in range(self.version().channels)]

    def set(self, channel: int | str, **fields) -> ChannelConfig:
        """Set fields of one channel (or ``"all"``), all or nothing: mode, id, bits, framing,
        f0_hz, f1_hz, rate_hz (Hz, 0.001 resolution). Returns the channel's new configuration."""
        if not fields:
            raise ValueError("nothing to set")
        parts = []
        for k, v in fields.items():
            if k not in _KEYS:
                raise ValueError(f"unknown channel field {k!r} (known: {sorted(set(_KEYS))})")
            parts.append(f"{_KEYS[k]}={_format_value(_KEYS[k], v)}")
        target = "ALL" if str(channel).lower() == "all" else str(int(channel))
        return ChannelConfig.parse(self.command(f"SET {target} " + " ".join(parts), expect="CH"))

    def configure(self, channel: int, config: ChannelConfig | dict) -> ChannelConfig:
        """Apply a whole channel configuration (e.g. one read back earlier)."""
        d = config.as_dict() if isinstance(config, ChannelConfig) else dict(config)
        keys = ("mode", "bits", "id", "framing", "f0_hz", "f1_hz", "rate_hz")
        return self.set(channel, **{k: d[k] for k in keys if k in d})

    def set_ids(self, ids: list[int], *, framing: str | None = None, bits: int | None = None, **common) -> list:
        """Put channels 0..len(ids)-1 in fsk mode with these IDs (plus any common fields), all or
        nothing: every ID is checked against its channel's ID bits before anything is sent, and
        if the rig still refuses a channel (e.g. ``ERR load``) the channels already changed are
        restored (in reverse, through configurations the rig accepted before) and the refusal is
        raised. The protocol's SET is atomic per channel only, so the driver owns this."""
        n_ch = self.version().channels
        if not ids:
            raise ValueError("give at least one ID")
        if len(ids) > n_ch:
            raise ValueError(f"{len(ids)} IDs for a rig with {n_ch} channels")
        if bits is not None and not 1 <= int(bits) <= 16:
            raise ValueError(f"bits must be in 1..16, got {bits}")
        old = [self.get(ch) for ch in range(len(ids))]
        bad = [
            f"channel {ch}: id {led_id} (needs 0..{2 ** (bits or o.bits) - 1} with {bits or o.bits} bits)"
            for ch, (led_id, o) in enumerate(zip(ids, old, strict=True))
            if not (isinstance(led_id, int) and 0 <= led_id < 2 ** (bits or o.bits))
        ]
        if bad:
            raise ValueError("nothing changed: " + "; ".join(bad))
        extra = dict(common)
        if framing is not None:
            extra["framing"] = framing
        if bits is not None:
            extra["bits"] = bits
        out: list[ChannelConfig] = []
        for ch, led_id in enumerate(ids):
            try:
                out.append(self.set(ch, mode="fsk", id=led_id, **extra))
            except RigCommandError:
                for back in range(ch - 1, -1, -1):
                    self.configure(back, old[back])
                raise
        return out

    def start(self) -> int:
        """Start all channels in sync; returns the rig's epoch counter."""
        return int(_fields(self.command("START", expect="START"))["epoch"])

    def stop(self) -> None:
        self.command("STOP", expect="STOP")

    def save(self) -> None:
        self.command("SAVE", expect="SAVE")

    def load(self) -> None:
        self.command("LOAD", expect="LOAD")

    def defaults(self) -> None:
        self.command("DEFAULTS", expect="DEFAULTS")

    def autostart(self, on: bool) -> None:
        self.command(f"AUTOSTART {int(bool(on))}", expect="AUTOSTART")

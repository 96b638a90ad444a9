"""occjax.rig driver: against the host build of the firmware core (pty and socket://), against the
AVR image running under simavr (pty bridge), and its error paths (loop://, dropped answers, lost port)."""

from __future__ import annotations

import socket
import subprocess
import threading
import time

import numpy as np
import pytest
import serial

from occjax.protocol import LineCode
from occjax.rig import ChannelConfig, Rig, RigCommandError, RigError, RigTimeout, sim, waveform
from tests.test_firmware_support import require_firmware, require_host_tier


@pytest.fixture()
def host(tmp_path):
    require_host_tier()
    proc = sim.spawn_host(eeprom=tmp_path / "eeprom.bin")
    yield proc
    proc.close()


def test_driver_typed_commands_against_host_core(host):
    log = []
    with Rig(host.port, timeout=1.0, log=log.append) as rig:
        v = rig.version()
        assert (v.mcu, v.channels, v.proto, v.tick_hz) == ("host", 6, 1, 2_000_000)
        ch = rig.get(0)
        assert ch == ChannelConfig(0, "fsk", 1, 5, "paper", 2000.0, 4000.0, 20.0, "D2")
        assert ch.line_code() == LineCode()
        new = rig.set(2, id=21, framing="robust", f0_hz=1500, f1_hz=3000, rate_hz=29.97)
        assert (new.id, new.framing, new.f0_hz, new.f1_hz, new.rate_hz) == (21, "robust", 1500.0, 3000.0, 29.97)
        assert rig.get(2) == new
        out = rig.set_ids([7, 8, 9], framing="robust")
        assert [c.id for c in out] == [7, 8, 9] and all(c.framing == "robust" for c in out)
        with pytest.raises(RigCommandError) as exc:
            rig.set(0, id=40)
        assert exc.value.reason == "range-id"
        assert rig.get(0).id == 7  # refused change left the channel alone
        with pytest.raises(ValueError):
            rig.set(0, colour="red")
        with pytest.raises(ValueError):
            rig.set(0, f0_hz=1000.0001)
        with pytest.raises(RigCommandError, match="load"):
            rig.set(1, f0_hz=4000, f1_hz=9000)
        assert rig.start() == 1
        st = rig.status()
        assert st.running and st.epoch == 1 and st.boot_eeprom == "eeprom-blank"
        rig.stop()
        assert not rig.status().running
        rig.save()
        rig.set(1, id=30)
        rig.load()
        assert rig.get(1).id == 8
        rig.defaults()
        assert rig.get(1).id == 2
        assert [c.channel for c in rig.channels()] == list(range(6))
    assert all(e["answer"].startswith(("OK", "ERR")) for e in log)
    assert any(e["command"] == "SET 0 id=40" and e["answer"] == "ERR range-id" for e in log)


def test_driver_reconnects_after_lost_port(host):
    rig = Rig(host.port, timeout=0.5, retries=2)
    rig._ser.close()  # the port goes away under the driver
    assert rig.version().mcu == "host"
    assert rig.reconnects == 1
    rig.close()


def test_driver_retries_a_dropped_answer(host):
    class Lossy:
        """Drops the first command after open (as line noise would)."""

        def __init__(self, *a, **kw):
            self._s = serial.serial_for_url(*a, **kw)
            self.drop = 0

        def write(self, data):
            if data != b"\n" and self.drop == 1:
                self.drop += 1
                return len(data)
            if data != b"\n":
                self.drop += 1
            return self._s.write(data)

        def __getattr__(self, name):
            return getattr(self._s, name)

    log = []
    rig = Rig(host.port, timeout=1.0, retries=2, serial_factory=Lossy, log=log.append)
    assert rig.status().cmds >= 1
    assert log[-1]["attempt"] == 1  # the first try timed out, the retry answered
    rig.close()


def test_driver_errors_are_clear():
    with pytest.raises(RigTimeout, match="no answer to 'PING'"):
        Rig("loop://", timeout=0.2, retries=1)  # hears only its own echo
    with pytest.raises(RigError, match="cannot open rig port"):
        Rig("/dev/nonexistent-rig-port")


def test_driver_over_socket_url(tmp_path):
    require_host_tier()
    proc = subprocess.Popen([str(sim.HOST)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, bufsize=0)
    srv = socket.create_server(("127.0.0.1", 0))
    port = srv.getsockname()[1]

    def relay():
        conn, _ = srv.accept()

        def down():
            while data := proc.stdout.read1(4096) if hasattr(proc.stdout, "read1") else proc.stdout.read(1):
                conn.sendall(data)

        threading.Thread(target=down, daemon=True).start()
        while data := conn.recv(4096):
            proc.stdin.write(data)
        conn.close()

    t = threading.Thread(target=relay, daemon=True)
    t.start()
    try:
        with Rig(f"socket://127.0.0.1:{port}", timeout=1.0) as rig:
            assert rig.version().mcu == "host"
            assert rig.set(3, id=11).id == 11
    finally:
        srv.close()
        proc.stdin.close()
        proc.wait(5)


def test_driver_against_simulated_mcu_over_pty(tmp_path):
    """The real firmware under simavr (real-time paced) through a pty: set IDs, start, and the
    recorded pins carry exactly those packets."""
    require_firmware()
    edges = tmp_path / "edges.bin"
    proc = sim.spawn_sim(speed=0, edges=edges, summary=tmp_path / "summary.json")  # unpaced
    try:
        with Rig(proc.port, timeout=2.0, retries=3) as rig:
            v = rig.version()
            assert (v.mcu, v.f_cpu, v.channels) == ("atmega328p", 16_000_000, 6)
            ids = [3, 12, 21, 30]
            rig.set_ids(ids, framing="robust")
            rig.set(4, mode="off")
            rig.set(5, mode="off")
            rig.start()
            t_start = rig.status().uptime_ms  # the MCU's own (simulated) clock
            deadline = time.monotonic() + 60
            while (st := rig.status()).uptime_ms - t_start < 1200 and time.monotonic() < deadline:
                time.sleep(0.1)
            assert st.running and st.raw.get("late_edges") == "0", st
            rig.stop()
    finally:
        proc.close()
    rec = np.fromfile(edges, dtype=sim.EDGE_DTYPE)
    ch = waveform.split_edges(rec, sim.F_CPU)
    code = LineCode(framing="robust")
    for k, led_id in enumerate(ids):
        t, lv = ch[sim.LED_PINS[k]]
        # one START: the channel's first edge is t0 (all channels rise together)
        n = int((t[-1] - t[0]) * code.symbol_rate_hz) - 1
        assert n >= code.packet_length
        a = waveform.analyse_fsk(t, lv, code, n, led_id=led_id)
        assert a.decode.status == "ok" and a.decode.led_id == led_id and a.exact, (k, a.decode)


def test_set_ids_validates_every_id_before_changing_any_channel(host, capsys):
    from occjax.cli import main

    with Rig(host.port, timeout=1.0) as rig:
        before = rig.channels()
        with pytest.raises(ValueError, match=r"nothing changed: channel 2: id 99 \(needs 0..31 with 5 bits\)"):
            rig.set_ids([5, 6, 99])
        with pytest.raises(ValueError, match="7 IDs for a rig with 6 channels"):
            rig.set_ids([1, 2, 3, 4, 5, 6, 7])
        assert rig.channels() == before
        assert [c.id for c in rig.set_ids([5, 6, 99], bits=7)] == [5, 6, 99]  # 99 fits in 7 bits
        rig.defaults()
    assert main(["rig", "--port", host.port, "ids", "5", "6", "99"]) == 1
    assert "nothing changed: channel 2: id 99" in capsys.readouterr().err
    with Rig(host.port, timeout=1.0) as rig:
        assert rig.channels() == before


def test_set_ids_restores_the_channels_it_changed_when_the_rig_refuses_one(host):
    """Channel 0 accepts the new subcarriers, channel 1 then breaks the CPU-load limit (ERR load):
    the driver puts channel 0 back and raises the refusal."""
    with Rig(host.port, timeout=1.0) as rig:
        for ch in range(4):
            rig.set(ch, f0_hz=1000, f1_hz=2000)
        before = rig.channels()
        log = []
        rig.log = log.append
        with pytest.raises(RigCommandError, match="load"):
            rig.set_ids([11, 12, 13, 14], f0_hz=3000, f1_hz=6000)
        sets = [(e["command"].split()[1], e["answer"].split()[0]) for e in log if e["command"].startswith("SET")]
        assert sets[:2] == [("0", "OK"), ("1", "ERR")], sets  # channel 0 was changed, then restored
        assert rig.channels() == before


def test_pipeline_keeps_within_the_receive_buffer_and_loses_nothing(tmp_path):
    """The AVR image under simavr: 100 commands pipelined with credit flow control all get their
    normal answer (none ERR overrun) in order; the same 100 written at once overrun the buffer
    (and still get exactly one answer each)."""
    require_firmware()
    lines = [["GET 0", "PING", "VERSION?", "GET 5"][k % 4] for k in range(100)]
    proc = sim.spawn_sim(speed=0)
    try:
        with Rig(proc.port, timeout=3.0) as rig:
            ref = {c: rig.command(c) for c in set(lines)}
            t0 = time.monotonic()
            answers = rig.pipeline(lines)
            dt_pipe = time.monotonic() - t0
            assert answers == ["OK " + ref[c] for c in lines]
            rig._drain()
            rig._ser.write(b"".join(c.encode() + b"\n" for c in lines))  # unpaced
            raw = [rig._readline(time.monotonic() + 5) for _ in lines]
            assert None not in raw and raw.count("ERR overrun") > 10, raw
            assert all(a in ("OK " + ref[c], "ERR overrun") for a, c in zip(raw, lines, strict=True))
            assert rig.command("PING") == "PONG"
            with pytest.raises(ValueError, match="one non-blank line"):
                rig.pipeline(["PING", " "])
    finally:
        proc.close()
    print(f"pipelined 100 commands in {dt_pipe:.2f} s wall (simulated MCU)")

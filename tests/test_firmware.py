"""Firmware tiers: the host build of the C core (ASan/UBSan unit tests against the shared vectors,
bounded fuzz) and the AVR image executed under the simavr harness, measured from its pin edges
and decoded with occjax.protocol."""

from __future__ import annotations

import math
import random
import re
import subprocess

import numpy as np
import pytest

from occjax.protocol import LineCode
from occjax.rig import sim, waveform
from tests.test_firmware_support import require_firmware, require_host_tier

F_CPU = sim.F_CPU


@pytest.fixture(scope="module")
def firmware():
    require_firmware()


@pytest.fixture(scope="module")
def host_tier():
    require_host_tier()


# -- host tier ---------------------------------------------------------------------------------


def test_host_unit_tests_match_shared_vectors(host_tier):
    out = subprocess.run([str(sim.BUILD_DIR / "host" / "test_core")], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr
    m = re.search(r"(\d+) checks, 0 failures", out.stdout)
    assert m and int(m.group(1)) > 1000, out.stdout


def test_host_tier_fails_when_vectors_disagree(host_tier, tmp_path):
    """The C test really reads the vectors: a corrupted copy must make it fail."""
    import json

    vec = json.loads((sim.FIRMWARE_DIR.parent / "tests" / "vectors" / "line_code.json").read_text())
    vec["framings"]["robust"]["packets"]["7"] = "0001010110101001"  # last pair flipped
    bad = tmp_path / "line_code.json"
    bad.write_text(json.dumps(vec))
    build = tmp_path / "build"
    proc = subprocess.run(
        ["make", "-C", str(sim.FIRMWARE_DIR), f"BUILD={build}", f"VECTORS={bad}", f"{build}/host/test_core"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = subprocess.run([str(build / "host" / "test_core")], capture_output=True, text=True, timeout=120)
    assert out.returncode == 1 and "robust id 7" in out.stderr, out.stdout + out.stderr


@pytest.mark.parametrize("seed", [1, 2])
def test_host_fuzz_of_command_parser(host_tier, seed):
    out = subprocess.run(
        [str(sim.BUILD_DIR / "host" / "fuzz_cmd"), "300000", str(seed)], capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stdout + out.stderr[-3000:]
    fields = dict(kv.split("=") for kv in out.stdout.split(":", 1)[1].split())
    print(out.stdout.strip())
    assert int(fields["violations"]) == 0
    assert int(fields["lines"]) > 250000 and int(fields["ok"]) > 1000 and int(fields["err"]) > 100000


# -- firmware tier (simavr) ----------------------------------------------------------------------

SET_RE = re.compile(r"^SET (\d) (.*)$")


def _session(commands: list[str], seconds: float):
    steps = ["wait 0.005"] + [f"send {c}" for c in commands] + ["send START", f"wait {seconds}", "send STATUS?"]
    res = sim.run_script(steps)
    for c in commands:
        cyc, ans = res.answer_to(c)
        assert ans.startswith("OK "), f"{c!r} -> {ans!r}"
    return res


def _configs(res: sim.ScriptResult) -> dict:
    """Channel configurations read back from the rig (GET answers), parsed like the driver does."""
    from occjax.rig.driver import ChannelConfig

    return {k: ChannelConfig.parse(res.answer_to(f"GET {k}")[1][3:]) for k in range(6)}


def _check_channels(res: sim.ScriptResult, cfg: dict, seconds: float) -> dict:
    """Measure every channel against its configuration; returns the worst-case numbers."""
    ch = waveform.split_edges(res.edges, F_CPU)
    start_cycle, ans = res.answer_to("START")
    assert ans.startswith("OK START")
    worst = {"freq_rel_err": 0.0, "boundary_err_s": 0.0, "half_period_dev_s": 0.0, "t0_spread_s": 0.0}
    t0s = []
    for k, c in cfg.items():
        pin = sim.LED_PINS[k]
        t, lv = ch.get(pin, (np.zeros(0), np.zeros(0, np.int8)))
        after = t >= (start_cycle / F_CPU - 0.01)
        t, lv = t[after], lv[after]
        if c.mode == "off":
            assert t.size == 0, f"channel {k} is off but has {t.size} edges"
        elif c.mode == "on":
            assert t.size <= 1 and (t.size == 0 or lv[-1] == 1), f"channel {k} is on but toggles"
        elif c.mode == "tone":
            a = waveform.analyse_tone(t, lv, t[0], t[-1])
            t0s.append(t[0])
            err = a.freq_hz / c.f0_hz - 1
            assert abs(err) < 1e-3, f"tone channel {k}: {a.freq_hz} Hz vs {c.f0_hz}"
            assert abs(a.duty - 0.5) < 0.01
            worst["freq_rel_err"] = max(worst["freq_rel_err"], abs(err))
            worst["half_period_dev_s"] = max(worst["half_period_dev_s"], a.half_period_rel_dev / (2 * c.f0_hz))
        else:
            code = c.line_code()
            n = int((seconds - 0.01) * c.rate_hz)
            assert n >= code.packet_length, "session too short for one packet"
            a = waveform.analyse_fsk(t, lv, code, n, led_id=c.id)
            t0s.append(a.t0)
            assert a.decode.status == "ok" and a.decode.led_id == c.id, (k, a.decode)
            assert a.exact, f"channel {k}: symbols {a.symbols} are not the packet stream of ID {c.id}"
            assert np.nanmax(np.abs(a.freq_rel_err)) < 1e-3, (k, a.freq_rel_err)
            assert np.nanmax(np.abs(a.boundary_err_s)) < 5e-6, (k, a.boundary_err_s)
            # 50 % within a symbol up to the part-period cut at each boundary
            assert abs(a.duty - 0.5) < 0.02 + 0.5 * c.rate_hz / min(c.f0_hz, c.f1_hz), (k, a.duty)
            worst["freq_rel_err"] = max(worst["freq_rel_err"], float(np.nanmax(np.abs(a.freq_rel_err))))
            worst["boundary_err_s"] = max(worst["boundary_err_s"], float(np.nanmax(np.abs(a.boundary_err_s))))
            h = 1 / (2 * max(c.f0_hz, c.f1_hz))
            worst["half_period_dev_s"] = max(worst["half_period_dev_s"], a.half_period_rel_dev * h)
    if t0s:
        worst["t0_spread_s"] = float(np.ptp(t0s))
    # every channel starts in sync; no half-period off by more than 3.5 us (tick 0.5 us, merged
    # near-coincident edges of different channels <= 1.5 us, interrupt jitter)
    assert worst["t0_spread_s"] < 1e-6, worst
    assert worst["half_period_dev_s"] < 3.5e-6, worst
    bt, bl = ch[sim.BUSY_PIN]
    worst["isr_load"] = waveform.busy_fraction(bt, bl, start_cycle / F_CPU, start_cycle / F_CPU + seconds)
    worst["speed_x_realtime"] = res.summary["speed_x_realtime"]
    return worst


CASES = {
    "paper-defaults": [],
    "robust-mixed": [
        "SET 0 framing=robust id=0",
        "SET 1 framing=robust id=31",
        "SET 2 id=13",
        "SET 3 framing=robust id=22 f0=1500 f1=3000",
        "SET 4 mode=off",
        "SET 5 mode=tone f0=1000",
    ],
    "odd-frequencies": [
        "SET 2 mode=off",
        "SET 3 mode=on",
        "SET 4 mode=off",
        "SET 5 mode=tone f0=333.333",
        "SET 0 framing=robust id=19 f0=1234.5 f1=3210.25 rate=29.97",
        "SET 1 id=9 f0=777.777 f1=1555.554 rate=7.5",
    ],
    "extremes": [
        "SET 1 mode=off",
        "SET 2 mode=off",
        "SET 3 mode=off",
        "SET 4 mode=off",
        "SET 5 mode=off",
        "SET 0 id=27 f0=100 f1=10000 rate=60",
    ],
}
CASES["six-tones"] = [f"SET {k} mode=tone f0={f}" for k, f in enumerate([800, 1000, 1300, 1700, 1900, 2300])]
SECONDS = {"six-tones": 0.5, "paper-defaults": 1.3, "robust-mixed": 1.7, "odd-frequencies": 1.75, "extremes": 0.5}


@pytest.mark.parametrize("case", list(CASES))
def test_firmware_channels_decode_and_time(firmware, case):
    cmds = CASES[case]
    seconds = SECONDS[case]
    steps_extra = [f"GET {k}" for k in range(6)]
    res = _session(cmds + steps_extra, seconds)
    status = res.answer_to("STATUS?")[1]
    assert "running=1" in status and "epoch=1" in status and "late_edges=0" in status, status
    worst = _check_channels(res, _configs(res), seconds)
    print(case, worst)


def test_firmware_query_driven_version_and_status(firmware):
    res = sim.run_script(["wait 0.005", "send VERSION?", "send STATUS?", "send GET 9", "send PING"], edges=False)
    assert res.answer_to("VERSION?")[1].startswith("OK VERSION occjax-rig fw=")
    assert "mcu=atmega328p f_cpu=16000000 tick_hz=2000000 channels=6" in res.answer_to("VERSION?")[1]
    st = res.answer_to("STATUS?")[1]
    assert "running=0" in st and "boot_eeprom=eeprom-blank" in st
    assert res.answer_to("GET 9")[1] == "ERR bad-channel"
    assert res.answer_to("PING")[1] == "OK PONG"
    assert not any(d == "!" for _, d, _ in res.transcript), res.transcript


def test_firmware_rejects_overload_and_keeps_config(firmware):
    res = sim.run_script(
        ["wait 0.005", "send GET 0", "send SET 0 f1=9000", "send SET 1 f0=2345 f1=4567", "send GET 0"], edges=False
    )
    assert res.answer_to("SET 0 f1=9000")[1] == "ERR load"
    assert res.answer_to("SET 1 f0=2345 f1=4567")[1] == "ERR load"
    assert res.answer_to("GET 0", 1)[1] == res.answer_to("GET 0", 0)[1]


def _junk_lines(rng: random.Random, n: int) -> list[bytes]:
    """Lines that are never valid commands: binary, overlong, or text starting with a bad keyword."""
    alphabet = b"SETGAL0123456789.=? \tmodefskidbtsrnpXYZ"
    out = []
    for k in range(n):
        kind = k % 4
        if kind == 0:
            b = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 80)))
            b = b.replace(b"\n", b"\x00").replace(b"\r", b"\x01") + b"\x00"  # at least one binary byte
        elif kind == 1:
            b = bytes(rng.choice(alphabet) for _ in range(rng.randrange(100, 300)))
        elif kind == 2:
            b = b"X" + bytes(rng.choice(alphabet) for _ in range(rng.randrange(0, 60)))
        else:
            b = rng.choice(
                [
                    b"SET 0 id=99999",
                    b"SET 7 id=1",
                    b"SET 0 f0=1e3",
                    b"START now",
                    b"SET 0 rate=61",
                    b"GET",
                    b"SET 0 mode=fsk id=3 id",
                    b"LOAD",
                    b"SET 0 bits=0",
                ]
            )
        out.append(b + rng.choice([b"\n", b"\r", b"\r\n"]))
    return out


def test_firmware_survives_uart_fuzz_while_emitting(firmware):
    """Junk over the UART while all channels run: every line gets ERR, the configuration, the
    schedule (no restart, no stretched half-period, exact packets) and the uptime survive."""
    rng = random.Random(5)
    junk = _junk_lines(rng, 240)
    steps = ["wait 0.005"] + [f"send GET {k}" for k in range(6)] + ["send START", "wait 0.02"]
    for line in junk:  # back to back at about the line rate (11.7 bytes/ms): no backlog at the end
        steps.append("raw " + line.hex())
        steps.append(f"wait {len(line) / 11000 + 0.001:.4f}")
    steps += ["wait 0.2"] + [f"send GET {k}" for k in range(6)] + ["send STATUS?"]
    res = sim.run_script(steps)
    answers = res.answers()
    n_err = sum(a.startswith("ERR ") for a in answers)
    assert n_err == len(junk), (n_err, len(junk), [a for a in answers if not a.startswith("OK")][:5])
    for k in range(6):
        assert res.answer_to(f"GET {k}", 1)[1] == res.answer_to(f"GET {k}", 0)[1]
    st = res.answer_to("STATUS?")[1]
    assert "running=1" in st and "epoch=1" in st and "late_edges=0" in st, st
    uptime = int(re.search(r"uptime_ms=(\d+)", st).group(1))
    sim_ms = res.sent_cycle("STATUS?") / F_CPU * 1000
    assert abs(uptime - sim_ms) < 5, (uptime, sim_ms)  # no reset
    seconds = (res.sent_cycle("STATUS?") - res.answer_to("START")[0]) / F_CPU
    worst = _check_channels(res, _configs(res), seconds - 0.01)
    n_bytes = sum(len(b) for b in junk)
    print(f"uart fuzz: {len(junk)} junk lines, {n_bytes} bytes, {n_err} ERR answers;", worst)


def test_firmware_eeprom_save_reset_load_and_corruption(firmware, tmp_path):
    ee = tmp_path / "eeprom.bin"
    steps = [
        "wait 0.005",
        "send SET 0 framing=robust id=9",
        "send SET 5 mode=tone f0=3000",
        "send AUTOSTART 1",
        "send SAVE",
        "send SET 0 id=3",
        "send LOAD",
        "send GET 0",
        "reset",
        "wait 0.005",
        "send STATUS?",
        "send GET 0",
        "send GET 5",
    ]
    res = sim.run_script(steps, edges=False, eeprom_out=ee)
    assert res.answer_to("SAVE")[1] == "OK SAVE"
    assert "id=9" in res.answer_to("GET 0", 0)[1] and "framing=robust" in res.answer_to("GET 0", 0)[1]
    st = res.answer_to("STATUS?")[1]
    assert "boot_eeprom=loaded" in st and "running=1" in st and "autostart=1" in st, st
    assert "id=9" in res.answer_to("GET 0", 1)[1] and "mode=tone" in res.answer_to("GET 5")[1]
    assert "f0=3000" in res.answer_to("GET 5")[1]

    # power cycle with the saved image: autostarts and emits the saved IDs
    res2 = sim.run_script(["wait 1.0", "send GET 0"], eeprom_in=ee)
    ch = waveform.split_edges(res2.edges, F_CPU)
    t, lv = ch[sim.LED_PINS[0]]
    a = waveform.analyse_fsk(t, lv, LineCode(framing="robust"), 19, led_id=9)
    assert a.exact and a.decode.led_id == 9

    # a corrupted image is refused at boot: defaults, not running
    img = bytearray(ee.read_bytes())
    img[20] ^= 0x10
    bad = tmp_path / "bad.bin"
    bad.write_bytes(bytes(img))
    res3 = sim.run_script(["wait 0.005", "send STATUS?", "send GET 0", "send LOAD"], edges=False, eeprom_in=bad)
    st = res3.answer_to("STATUS?")[1]
    assert "boot_eeprom=eeprom-crc" in st and "running=0" in st, st
    assert res3.answer_to("GET 0")[1].endswith("mode=fsk id=1 bits=5 framing=paper f0=2000 f1=4000 rate=20")
    assert res3.answer_to("LOAD")[1] == "ERR eeprom-crc"


def test_measured_frequency_matches_configuration_to_1e6(firmware):
    """Averaged over a symbol the subcarrier is exact (fractional tick accumulation), far inside
    the 0.1 % requirement; tested on a frequency whose half-period is not a whole tick."""
    cmds = [f"SET {k} mode=off" for k in range(1, 6)] + ["SET 0 f0=3001 f1=6543.21 rate=12.5 id=21", "GET 0"]
    res = _session(cmds, 1.0)
    t, lv = waveform.split_edges(res.edges, F_CPU)[sim.LED_PINS[0]]
    a = waveform.analyse_fsk(t, lv, LineCode(3001, 6543.21, 12.5), 12, led_id=21)
    assert a.exact
    assert np.nanmax(np.abs(a.freq_rel_err)) < 1e-5, a.freq_rel_err
    assert math.isfinite(a.half_period_rel_dev)
    assert "late_edges=0" in res.answer_to("STATUS?")[1]


@pytest.mark.parametrize("required", [False, True])
def test_missing_toolchain_skips_or_fails_under_ci(monkeypatch, required):
    """Without the AVR toolchain the firmware tests skip, naming what is missing; under CI
    (OCCJAX_REQUIRE_FIRMWARE=1) they fail instead."""
    import tests.test_firmware_support as fs

    monkeypatch.setattr(fs.sim, "missing_tools", lambda: ["avr-gcc", "libsimavr"])
    monkeypatch.setattr(fs, "REQUIRE", required)
    expected = pytest.fail.Exception if required else pytest.skip.Exception
    with pytest.raises(expected, match="avr-gcc, libsimavr"):
        fs.require_firmware()


def test_firmware_restarts_cleanly_on_change_stop_and_start(firmware):
    steps = [
        "wait 0.005",
        "send START",
        "wait 0.3",
        "send SET 0 id=7 framing=robust",
        "wait 0.2",
        "send STOP",
        "wait 0.05",
        "send START",
        "wait 0.9",
        "send STATUS?",
    ]
    res = sim.run_script(steps)
    st = res.answer_to("STATUS?")[1]
    assert "running=1" in st and "epoch=3" in st and "late_edges=0" in st, st
    t, lv = waveform.split_edges(res.edges, F_CPU)[sim.LED_PINS[0]]
    t_stop = res.answer_to("STOP")[0] / F_CPU
    t_last = res.sent_cycle("START", 1) / F_CPU
    assert not np.any((t > t_stop) & (t < t_last)), "edges while stopped"
    sel = t > t_last
    a = waveform.analyse_fsk(t[sel], lv[sel], LineCode(framing="robust"), 17, led_id=7)
    assert a.exact and a.decode.led_id == 7


def test_firmware_unpaced_commands_get_exactly_one_answer_each(firmware):
    """100 commands sent back to back (faster than the rig can answer: each answer is longer than
    its command) while all channels run: exactly one answer per line, in order, each the normal
    answer or ERR overrun; the next command is answered normally; the waveform is not disturbed.
    Before core/rig_rx.h: 79 answers of 100 (16 ERR overrun, 15 merged lines) and the next
    command mis-answered."""
    rng = random.Random(7)
    lines = [rng.choice([f"GET {k % 6}", "PING", "VERSION?", "FROB"]) for k in range(100)]
    terms = [rng.choice([b"\n", b"\r\n", b"\r"]) for _ in lines]
    data = b"".join(line.encode() + t for line, t in zip(lines, terms, strict=True))
    steps = ["wait 0.005"] + [f"send GET {k}" for k in range(6)] + ["send START", "wait 0.01", "raw " + data.hex()]
    steps += ["wait 1.5", "send PING", "send STATUS?"]
    res = sim.run_script(steps)
    answers = res.answers()
    before = {f"GET {k}": res.answer_to(f"GET {k}")[1] for k in range(6)}
    flood = answers[7 : 7 + len(lines)]
    assert len(answers) == 7 + len(lines) + 2, (len(answers), answers[-5:])
    expected = {**before, "PING": "OK PONG", "FROB": "ERR unknown-command"}
    n_ok = 0
    for line, a in zip(lines, flood, strict=True):
        if line == "VERSION?":
            assert a == "ERR overrun" or a.startswith("OK VERSION occjax-rig"), (line, a)
        else:
            assert a in (expected[line], "ERR overrun"), (line, a)
        n_ok += a != "ERR overrun"
    assert 10 <= n_ok < len(lines), n_ok  # some answered, some lost: both paths taken
    assert res.answer_to("PING")[1] == "OK PONG"
    st = res.answer_to("STATUS?")[1]
    assert "running=1" in st and "epoch=1" in st and "late_edges=0" in st, st
    seconds = (res.sent_cycle("STATUS?") - res.answer_to("START")[0]) / F_CPU
    worst = _check_channels(res, _configs(res), seconds - 0.01)
    print(f"unpaced: {len(lines)} lines, {n_ok} answered normally, {len(lines) - n_ok} ERR overrun;", worst)

"""The modulation-scheme protocol (occjax.modulation): a third scheme is one module.

``occjax/modulation/nrz.py`` (NRZ 2-FSK with a Barker-7 sync) is rendered by the simulator and
decoded by the decoder through :class:`ModulationScheme` alone; the recording round-trips its
parameters through meta.json; 2FSOOK and tones behave as before behind the same protocol.
"""

import dataclasses

import numpy as np
import pytest

from occjax.decode import decode_recording
from occjax.io import RecordingError, read_recording
from occjax.modulation import SCHEMES, ModulationScheme, scheme_from_meta
from occjax.modulation.nrz import BARKER7, NRZScheme
from occjax.protocol import LineCode, codebook

sim = pytest.importorskip("occjax.sim")


def _fail(field, msg):
    raise ValueError(f"{field}: {msg}")


def test_registry_and_round_trip():
    assert set(SCHEMES) == {"2fsook", "tone", "nrz"}
    assert all(issubclass(s, ModulationScheme) for s in SCHEMES.values())
    for mod, leds in [
        ({"scheme": "2fsook", "f0_hz": 2500.0, "framing": "robust"}, [{"id": 3}]),
        ({"scheme": "tone"}, [{"id": 1, "tone_hz": 2000.0}, {"id": 2, "tone_hz": 3000.0}]),
        ({"scheme": "nrz", "id_bits": 4, "symbol_rate_hz": 15.0}, [{"id": 9}]),
    ]:
        s = scheme_from_meta(mod, leds, _fail)
        assert s.name == mod["scheme"]
        again = scheme_from_meta(s.meta(), [{**led, **s.led_meta(led["id"])} for led in leds], _fail)
        assert again.meta() == s.meta() and again.frequencies_hz == s.frequencies_hz
    with pytest.raises(ValueError, match="modulation.id_bits"):
        scheme_from_meta({"scheme": "nrz", "id_bits": 2.5}, [], _fail)
    with pytest.raises(ValueError, match="leds\\[0\\].tone_hz"):
        scheme_from_meta({"scheme": "tone"}, [{"id": 1}], _fail)
    assert NRZScheme(id_bits=4).check_id(16) and not NRZScheme(id_bits=4).check_id(15)


def test_fsook_scheme_is_the_line_code():
    s = SCHEMES["2fsook"].from_meta({"scheme": "2fsook"}, [], _fail)
    assert np.array_equal(s.codebook(range(32)), codebook(LineCode()))
    assert s.symbol_freqs_hz == (2000.0, 4000.0) and s.symbol_rate_hz == 20.0


def test_nrz_packets_are_unique_at_every_alignment():
    """Barker-7 sync: no cyclic shift of one ID's packet equals another ID's packet (or itself)."""
    s = NRZScheme()
    book = s.codebook(range(s.n_ids)).astype(int)
    assert book.shape == (32, 12) and np.array_equal(book[5, :7], BARKER7)
    seen = {}
    for i, pk in enumerate(book):
        for r in range(len(pk)):
            key = tuple(np.roll(pk, r))
            assert seen.setdefault(key, (i, r)) == (i, r)


def test_nrz_rendered_and_decoded(tmp_path):
    """The paper's scene with the NRZ scheme instead of 2FSOOK: simulator -> meta.json -> decoder,
    every LED ID right (nothing outside occjax/modulation/nrz.py knows the scheme)."""
    sc = dataclasses.replace(sim.get_scenario("paper-table3"), scheme="nrz", code=NRZScheme())
    s = sim.Simulation(sc, n_frames=40, seed=5)
    rec = read_recording(s.write(tmp_path / "nrz"))
    assert rec.scheme == "nrz" and isinstance(rec.modulation, NRZScheme)
    res = decode_recording(rec)
    truth = {led.led_id for led in s.scene.leds if led.kind == "occ"}
    ok = {t["id"] for t in res.tracks if t["status"] == "ok"}
    assert ok == truth, res.tracks
    # every long track is decided
    assert all(t["status"] == "ok" for t in res.tracks if t["frames"] >= 20)


def test_unknown_scheme_is_a_recording_error(tmp_path):
    from occjax.io import write_recording

    meta = {
        "camera": {"width": 8, "height": 8},
        "modulation": {"scheme": "ook"},
        "leds": [{"id": 1, "position_m": [0, 0, 1]}],
    }
    with pytest.raises(RecordingError, match="modulation.scheme"):
        write_recording(tmp_path / "r", meta, [np.zeros((8, 8), np.uint8)])

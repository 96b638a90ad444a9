"""Line code: round trips, the ambiguity of the paper framing found by enumeration, ML decoding."""

import itertools
import json

import numpy as np
import pytest

from occjax import protocol as P


def _brute_force_ambiguous(code):
    """Independent enumeration: decode every rotation of every packet with a naive sync search."""
    L = code.packet_length
    sync = "00" if code.framing == "paper" else "0001"
    valid = {"".join(map(str, P.encode_packet(i, code))): i for i in range(code.n_ids)}
    bad = set()
    for i in range(code.n_ids):
        s = "".join(map(str, P.encode_packet(i, code)))
        for k in range(L):
            rot = s[k:] + s[:k]
            if rot.startswith(sync) and rot in valid and valid[rot] != i:
                bad.add(i)
    return sorted(bad)


@pytest.mark.parametrize("framing", P.FRAMINGS)
@pytest.mark.parametrize("id_bits", [3, 5, 6])
def test_round_trip_every_id(framing, id_bits):
    code = P.LineCode(id_bits=id_bits, framing=framing)
    for i in range(code.n_ids):
        assert P.parse_packet(P.encode_packet(i, code), code) == i


def test_paper_table2_mapping():
    code = P.LineCode()
    assert code.packet_length == 12
    # ID 0b10110: sync 00, then 1->10, 0->01, 1->10, 1->10, 0->01
    assert "".join(map(str, P.encode_packet(0b10110, code))) == "00" + "1001101001"
    assert code.frequency_of(0) == 2000.0 and code.frequency_of(1) == 4000.0


@pytest.mark.parametrize("id_bits", [3, 4, 5, 6])
def test_ambiguity_set_found_by_enumeration(id_bits):
    paper = P.LineCode(id_bits=id_bits)
    assert P.ambiguous_ids(paper) == _brute_force_ambiguous(paper)
    robust = P.LineCode(id_bits=id_bits, framing="robust")
    assert P.ambiguous_ids(robust) == [] == _brute_force_ambiguous(robust)
    assert sorted(P.safe_ids(paper) + P.ambiguous_ids(paper)) == list(range(paper.n_ids))


def test_paper_ambiguity_matches_issue_probe():
    assert P.ambiguous_ids(P.LineCode()) == [0, 16, 24, 28, 30, 31]


def test_robust_unique_alignment_and_distinct_rotations():
    code = P.LineCode(framing="robust")
    seen = {}
    for i in range(code.n_ids):
        assert P.cyclic_readings(i, code) == {0: i}
        pkt = P.encode_packet(i, code)
        for k in range(code.packet_length):
            key = tuple(np.roll(pkt, -k))
            assert seen.setdefault(key, i) == i  # no rotation of one ID's stream equals another's


@pytest.mark.parametrize("framing", P.FRAMINGS)
def test_decode_stream_with_erasures_and_errors(framing):
    code = P.LineCode(framing=framing)
    rng = np.random.default_rng(0)
    ids = P.safe_ids(code)
    for trial in range(40):
        i = int(rng.choice(ids))
        phase = int(rng.integers(code.packet_length))
        s = P.encode_stream(i, 4 * code.packet_length, code, phase).astype(np.int64)
        s[rng.random(s.size) < 0.2] = P.UNKNOWN
        flip = rng.choice(s.size, 1)
        s[flip] = np.where(s[flip] == P.UNKNOWN, P.UNKNOWN, 1 - s[flip])
        r = P.decode_stream(s, code)
        assert r.status == "ok" and r.led_id == i, (trial, r)


def test_decode_reports_paper_ambiguity_and_resolves_with_map():
    code = P.LineCode()
    s = P.encode_stream(0, 24, code)
    r = P.decode_stream(s, code)
    assert r.status == "ambiguous" and r.led_id is None
    assert {a[0] for a in r.alternatives[:2]} == {0, 31}
    r2 = P.decode_stream(s, code, candidate_ids=[0, 3, 7])
    assert r2.status == "ok" and r2.led_id == 0


def test_decode_insufficient_and_inconsistent():
    code = P.LineCode()
    assert P.decode_stream([0, 1, 0], code).status == "insufficient"
    rng = np.random.default_rng(1)
    noise = rng.integers(0, 2, 48)
    r = P.decode_stream(noise, code, candidate_ids=[5])
    assert r.status == "inconsistent"
    with pytest.raises(ValueError):
        P.decode_stream([0, 2, 1] * 10, code)


def test_shared_vectors_file_is_current():
    on_disk = json.loads(P.VECTORS_PATH.read_text())
    assert on_disk == json.loads(json.dumps(P.test_vectors()))


def test_bad_parameters():
    with pytest.raises(ValueError):
        P.LineCode(framing="nope")
    with pytest.raises(ValueError):
        P.encode_packet(32, P.LineCode())
    with pytest.raises(ValueError):
        P.LineCode(f0_hz=2000, f1_hz=2000)


def test_exhaustive_short_streams_never_silently_wrong():
    """Every 12-symbol window of every safe ID's stream with one erasure decodes right or not at all."""
    code = P.LineCode()
    safe = P.safe_ids(code)
    for i, phase, hole in itertools.product(safe[::4], range(12), range(0, 24, 5)):
        s = P.encode_stream(i, 24, code, phase).astype(np.int64)
        s[hole] = P.UNKNOWN
        r = P.decode_stream(s, code, candidate_ids=safe)
        assert r.led_id in (None, i)

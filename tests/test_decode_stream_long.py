"""Long tracks are scored in windows: memory stays linear in the track length, answers unchanged."""

import resource

import numpy as np
import pytest
from test_decode_stream import _observe

from occjax.decode.stream import _windows, decode_track
from occjax.protocol import LineCode


def test_windows_partition_in_time_order():
    t = np.array([5.0, 0.0, 41.0, 19.9, 20.0, 39.99])
    w = _windows(t, 20.0)
    assert [sorted(t[i].tolist()) for i in w] == [[0.0, 5.0, 19.9], [20.0, 39.99], [41.0]]
    assert sorted(np.concatenate(w).tolist()) == list(range(6))


@pytest.mark.parametrize("offset", [-0.0087, 0.0062])
def test_ten_minute_track_decodes_in_bounded_memory(offset):
    """12,000 frames (10 min, ~100 symbol slips): right ID, clock recovered, < 300 MiB extra."""
    code = LineCode(framing="robust")
    t, s = _observe(13, code, 12000, offset, 0.017, p_err=0.02, p_miss=0.05, seed=5)
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    r = decode_track(t, s, code, candidate_ids=[2, 9, 13, 30])
    grown = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024 - before
    assert r.status == "ok" and r.led_id == 13
    assert abs(r.clock_offset - offset) < 5e-4
    assert grown < 300, f"peak RSS grew by {grown:.0f} MiB"


def test_windowed_and_single_window_agree_on_short_tracks():
    code = LineCode()
    t, s = _observe(5, code, 300, 0.004, 0.02, p_err=0.03, seed=1)
    a = decode_track(t, s, code, max_window_s=1e9)
    b = decode_track(t, s, code, max_window_s=5.0)
    assert a.led_id == b.led_id == 5 and a.status == b.status == "ok"

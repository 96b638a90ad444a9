"""The recording model's variance-component / LED-rejection loop on a gross fault stops at the
round that shows it (occjax.geometry.recording._gross_and_settled), with the same verdict; a fit
that is a noise level never stops early."""

import copy

import numpy as np
import pytest

import occjax.geometry.recording as recording
from occjax.locate import locate_recording


def _diagonal_swap(rec, decoded, n):
    """The first ``n`` frames of the shipped recording with a diagonal of its 2 x 2 LED layout
    swapped in the map (the farthest pair seen together)."""
    dec = copy.copy(decoded)
    dec.frames = decoded.frames[:n]
    pos = {led["id"]: np.asarray(led["position_m"], float) for led in rec.leds}
    ids = sorted({d["id"] for fr in dec.frames for d in fr["leds"] if d.get("id") is not None})
    a, b = max(((i, j) for i in ids for j in ids if i < j), key=lambda p: np.linalg.norm(pos[p[0]] - pos[p[1]]))
    r = copy.deepcopy(rec)
    la, lb = (next(led for led in r.leds if led["id"] == i) for i in (a, b))
    la["position_m"], lb["position_m"] = lb["position_m"], la["position_m"]
    return r, dec


def _spy(monkeypatch, early_stop=True):
    """Record each _fit_variances call's LM iterations and whether it stopped early."""
    fits, real_fit, real_stop = [], recording._fit_variances, recording._gross_and_settled
    stops = []

    def stop(*a):
        s = real_stop(*a) if early_stop else False
        stops.append(s)
        return s

    def fit(*a, **k):
        stops.clear()
        out = real_fit(*a, **k)
        fits.append((out["n_iter"], any(stops), float(out["s2_pix"])))
        return out

    monkeypatch.setattr(recording, "_fit_variances", fit)
    monkeypatch.setattr(recording, "_gross_and_settled", stop)
    return fits


def _outcome(res):
    return (
        [f["status"] for f in res.frames],
        np.array([f["position_m"] or [np.nan] * 3 for f in res.frames], float),
        [sorted(x["id"] for x in f["rejected_leds"]) for f in res.frames],
    )


def test_a_swapped_diagonal_stops_at_the_round_that_shows_it(rec, decoded, monkeypatch):
    """12 frames, a diagonal swapped: the LM finds no minimum (cameras run off; 400 iterations a
    round, not converged) at a pixel factor of ~1e4. Before, the loop ran seven such rounds in one
    fit (2800 LM iterations; 3694 over the solve); now each fit stops at the first round with
    nothing left to reject. The verdict is the same: the recording model is set aside, every frame
    as per frame (ambiguous)."""
    r, dec = _diagonal_swap(rec, decoded, 12)
    fits = _spy(monkeypatch)
    after = locate_recording(r, decoded=dec)
    assert after.recording.get("set_aside"), after.recording
    assert fits and max(n for n, _, _ in fits) <= 1200, fits  # <= 3 rounds of a non-converging LM
    stopped = [s2 for _, s, s2 in fits if s]
    assert stopped and min(stopped) > recording.MAX_VARIANCE_FACTOR
    fits.clear()
    monkeypatch.setattr(recording, "_gross_and_settled", lambda *a: False)
    before = locate_recording(r, decoded=dec)
    assert max(n for n, _, _ in fits) > 1200  # the loop as it was: the bound above fails there
    (s0, p0, j0), (s1, p1, j1) = _outcome(before), _outcome(after)
    assert s0 == s1 and j0 == j1 and "ambiguous" in s1
    np.testing.assert_allclose(p1, p0, atol=1e-9)


@pytest.mark.parametrize("fault", ["clean", "IMU in degrees"])
def test_a_fit_that_converges_never_stops_early(rec, decoded, monkeypatch, fault):
    """The clean recording and one whose IMU is in degrees (the recording model then solved
    without it): every fit converges, the early stop never fires, the result is unchanged."""
    r = copy.deepcopy(rec)
    if fault == "IMU in degrees":
        for col in ("roll_rad", "pitch_rad"):
            r.imu[col] = np.rad2deg(r.imu[col])
    dec = copy.copy(decoded)
    dec.frames = decoded.frames[:12]
    fits = _spy(monkeypatch)
    res = locate_recording(r, decoded=dec)
    assert fits and not any(s for _, s, _ in fits), fits
    assert all(f["status"] == "ok" for f in res.frames)

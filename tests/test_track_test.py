"""per_frame_motion.image_tracks / track_test: the per-frame motion shifts tested against the LEDs'
own image tracks (closed-form image motion), and locate's use of it (a contradicted frame is not
`ok`)."""

from __future__ import annotations

import types

import numpy as np
import pytest

from occjax.per_frame_motion import image_tracks, track_test

ROW_S, EXP_S, DT = 20e-6, 1e-4, 1 / 30


def _tracks(accel_px_s2=0.0, n=12, seed=0, sigma=0.05):
    """n frames of 4 LEDs whose images move at 120 px/s (plus a constant acceleration along x), each
    centre measured at its own read-out time tau = v_line ROW_S + EXP_S / 2; returns the measured
    centres, the true motion shift u(tau) - u(0) of each, the inputs of image_tracks."""
    rng = np.random.default_rng(seed)
    base = np.array([[100.0, 80.0], [400.0, 300.0], [650.0, 120.0], [250.0, 520.0]])
    vel, acc = np.array([90.0, -80.0]), np.array([accel_px_s2, 0.0])
    t = np.arange(n) * DT
    pos = lambda s: base[None] + vel * s[..., None, None] + 0.5 * acc * s[..., None, None] ** 2
    u0 = pos(t)  # (n, 4, 2) images at the frame starts
    tau = u0[..., 1] * ROW_S + 0.5 * EXP_S  # (the line of the start image: tau moves < 1e-4 s)
    u = u0 + vel * tau[..., None] + 0.5 * acc * ((t[:, None] + tau) ** 2 - t[:, None] ** 2)[..., None]
    shift = u - u0
    cov = np.broadcast_to(sigma**2 * np.eye(2), (n, 4, 2, 2)).copy()
    meas = u + sigma * rng.standard_normal(u.shape)
    mask = np.ones((n, 4), bool)
    ids = [[1, 6, 17, 22]] * n
    return meas, shift, tau, cov, mask, ids, t


@pytest.mark.parametrize("accel", [0.0, 3000.0, -6000.0])  # px/s^2: a sway reverses the image in 1-2 frames
def test_the_true_motion_passes(accel):
    meas, shift, tau, cov, mask, ids, t = _tracks(accel)
    v, cv = image_tracks(meas, mask, ids, t, tau, cov, 2.5 * DT)
    tt = track_test(shift, tau, cov, v, cv, mask)
    assert np.all(tt.dof == 8)
    assert not tt.contradicted().any(), tt.p_value
    # the track velocity is the image velocity at the centres' own times, within its noise
    true_v = np.array([90.0, -80.0]) + np.array([accel, 0.0])[None, None] * (t[:, None] + tau)[..., None]
    err = (v - true_v)[1:-1]  # two-sided frames
    assert np.all(np.abs(err) < 5 * np.sqrt(np.diagonal(cv[1:-1], axis1=-2, axis2=-1)))


def test_a_wrong_motion_is_contradicted_whatever_its_own_covariance():
    """A motion shift of hundreds of px (the fixes of a wrong ID jumping metres between frames)
    against tracks that move 3-4 px a frame: contradicted in every frame; a shift a few track
    sigmas off in one frame only there."""
    meas, shift, tau, cov, mask, ids, t = _tracks(0.0)
    v, cv = image_tracks(meas, mask, ids, t, tau, cov, 2.5 * DT)
    wrong = shift + np.array([400.0, -250.0])
    assert track_test(wrong, tau, cov, v, cv, mask).contradicted().all()
    one = shift.copy()
    one[5] += 3.0
    bad = track_test(one, tau, cov, v, cv, mask).contradicted()
    assert bad[5] and bad.sum() == 1, np.flatnonzero(bad)


def test_no_track_no_test_and_one_sided_ends():
    """An LED seen in one frame only has no track (NaN velocity, no dof); the first and last frames
    have one side and are still tested (a one-sided velocity, its change unknown); frames farther
    apart than the gap have no neighbours."""
    meas, shift, tau, cov, mask, ids, t = _tracks(0.0, n=5)
    ids = [[1, 6, 17, 22], [1, 6, 17, 99], [1, 6, 17, 22], [1, 6, 17, 22], [1, 6, 17, 22]]
    v, cv = image_tracks(meas, mask, ids, t, tau, cov, 2.5 * DT)
    assert np.all(np.isnan(v[1, 3])) and np.all(np.isnan(v[0, 3]))  # 99 seen once; 22's neighbour lost it
    assert np.all(np.isfinite(v[0, :3])) and np.all(np.isfinite(v[4])) and np.all(np.isfinite(v[2, 3]))
    tt = track_test(shift, tau, cov, v, cv, mask)
    assert tt.dof.tolist() == [6, 6, 8, 8, 8]
    assert not tt.contradicted().any()
    v2, _ = image_tracks(meas, mask, ids, t * 10, tau, cov, 2.5 * DT)  # farther apart than the gap
    assert np.all(np.isnan(v2))


def test_locate_marks_a_contradicted_frame_unverified():
    """locate._track_reasons + _motion_untested: an `ok` frame whose motion the tracks contradict
    becomes `unverified` with the reason; the others keep theirs."""
    from occjax.locate import _motion_untested, _track_reasons
    from occjax.per_frame_motion import TrackTest

    tt = TrackTest(np.array([1.0, 900.0, 2.0]), np.array([6, 6, 6]), np.array([0.9, 1e-12, 0.8]), np.zeros((3, 3, 2)))
    fs = types.SimpleNamespace(tracks=tt)
    msgs: list[str] = []
    reason = _track_reasons(fs, np.array([None, None, "motion untested: velocities disagree"], dtype=object), msgs)
    assert reason[2] == "motion untested: velocities disagree"  # not contradicted: its own reason kept
    sol = {"status": np.array(["ok", "ok", "ok"], dtype=object)}
    checks = [{}, {}, {}]
    _motion_untested(sol, checks, np.zeros(3, bool), msgs, reason)
    assert sol["status"].tolist() == ["ok", "unverified", "unverified"]
    assert "image tracks" in checks[1]["status_reason"]
    assert any("contradicts the LEDs' image" in m for m in msgs)

"""LED centres moved to their frame's start (occjax.geometry.frame_start) and the per-frame path that
uses them (occjax.per_frame_motion.frame_start_model), against an independent rolling-shutter render of
points: scipy's Slerp between the frames' poses and cv2.projectPoints."""

import types

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from occjax.geometry.frame_start import frame_start_points, motion_partners
from occjax.geometry.rotation import attitude_to_R_wc

ROW_S, EXP_S, FPS = 40e-6, 1e-4, 20.0
F_PX, CX, CY, W, H = 650.0, 399.5, 299.5, 800, 600
LEDS = np.array([[-0.6, -0.5, 3.0], [0.7, -0.4, 3.0], [-0.5, 0.6, 3.0], [0.6, 0.5, 3.0], [0.05, 0.1, 3.0]])


def _walk(n, rng, tilt_deg=(2.0, 3.0)):
    """n frame-start poses (R world->camera (n, 3, 3), C (n, 3)): ~1 m/s, jittered angular rate;
    roll and pitch oscillate with amplitudes ``tilt_deg``."""
    C = np.zeros((n, 3))
    C[:, 0] = np.linspace(-0.6, 0.6, n) + 0.01 * rng.standard_normal(n)
    C[:, 1] = 0.2 * np.sin(np.arange(n) / 3.0)
    C[:, 2] = 1.2 + 0.02 * rng.standard_normal(n)
    R = np.empty((n, 3, 3))
    for i in range(n):
        roll, pitch, yaw = np.deg2rad([tilt_deg[0] * np.sin(i / 2.0), tilt_deg[1] * np.cos(i / 2.5), 10.0 + 2.0 * i])
        R_wc = np.asarray(attitude_to_R_wc(roll, pitch, yaw))  # roll = pitch = 0: the camera looks up
        R[i] = R_wc.T
    return R, C


def _project(R, C, P):
    rvec, _ = cv2.Rodrigues(R)
    K = np.array([[F_PX, 0, CX], [0, F_PX, CY], [0, 0, 1.0]])
    uv, _ = cv2.projectPoints(P[None], rvec, -R @ C, K, np.zeros(5))
    return uv.reshape(2)


def _rolling_shutter_render(R, C, t, rng, sigma_px):
    """Frames 0..n-2: each LED imaged at the pose of its own row time (Slerp / linear between frame
    i and i + 1, the time solved by fixed-point iteration), plus Gaussian noise."""
    n = len(t) - 1
    uv = np.zeros((n, len(LEDS), 2))
    for i in range(n):
        slerp = Slerp([0.0, 1.0], Rotation.from_matrix(R[i : i + 2]))
        for j, P in enumerate(LEDS):
            u = _project(R[i], C[i], P)
            for _ in range(30):
                s = (max(u[1], 0.0) * ROW_S + 0.5 * EXP_S) / (t[i + 1] - t[i])
                u = _project(slerp([s]).as_matrix()[0], C[i] + s * (C[i + 1] - C[i]), P)
            uv[i, j] = u
    return uv + sigma_px * rng.standard_normal(uv.shape)


@pytest.fixture(scope="module")
def walk():
    rng = np.random.default_rng(5)
    n = 13
    R, C = _walk(n, rng)
    t = np.arange(n) / FPS
    uv = _rolling_shutter_render(R, C, t, rng, 0.0)
    start = np.array([[_project(R[i], C[i], P) for P in LEDS] for i in range(n - 1)])
    return R, C, t, uv, start


def test_motion_partners():
    t = np.array([0.0, 0.05, 0.10, 0.15, 0.5, 0.55])
    ok = np.array([True, True, False, True, True, True])
    p1, n1, p2, n2 = motion_partners(t, ok, 0.125)
    # 0: next; 1: previous (2 unusable); 2: none; 3: previous 2 unusable, next 4 beyond the gap -> none
    np.testing.assert_array_equal(p1, [0, 0, 2, 3, 4, 4])
    np.testing.assert_array_equal(n1, [1, 1, 2, 3, 5, 5])
    np.testing.assert_array_equal((p2, n2), (np.arange(6), np.arange(6)))  # nowhere both sides
    p1, n1, p2, n2 = motion_partners(np.arange(4) * 0.05, np.ones(4, bool), 0.125)
    np.testing.assert_array_equal((p2, n2), ([0, 0, 1, 3], [0, 1, 2, 3]))  # last: one side


def test_true_poses_move_the_centres_to_the_frame_start(walk):
    """With the true poses the moved centres are cv2's projections at the frame start (the
    rolling-shutter skew, several px here, removed to 1e-6 px) on every frame with a next frame."""
    R, C, t, uv, start = walk
    n = len(uv)
    mask = np.ones((n, len(LEDS)), bool)
    leds = np.broadcast_to(LEDS, (n, len(LEDS), 3))
    rvec = np.stack([cv2.Rodrigues(r)[0].ravel() for r in R[:n]])
    out, cov, moved, shift = frame_start_points(
        uv, leds, mask, np.zeros(mask.shape), rvec, C[:n], np.zeros((n, 6, 6)), np.ones(n, bool), t[:n],
        F_PX, CX, CY, None, "rows", ROW_S, EXP_S,
    )  # fmt: skip
    assert moved.all()
    skew = np.abs(uv - start).max()
    assert skew > 2.0  # the test has something to remove
    # the last frame uses the previous one (one-sided): not exact, but closer than not moving it
    np.testing.assert_allclose(out[:-1], start[:-1], atol=1e-6)
    assert np.abs(out[-1] - start[-1]).max() < 0.5 * np.abs(uv[-1] - start[-1]).max()
    # zero pose covariances: cov is the other side's motion minus this one's (the whole motion on
    # the first and last frame, one side only), per LED the outer product of that difference
    d_first = shift[0]
    np.testing.assert_allclose(cov[0], d_first[:, :, None] * d_first[:, None, :], atol=1e-9)
    assert np.all(np.linalg.eigvalsh(cov) >= -1e-9)
    # without a read-out time nothing moves (no radius: no outline shift)
    still, c0, m0, _ = frame_start_points(
        uv, leds, mask, np.zeros(mask.shape), rvec, C[:n], np.zeros((n, 6, 6)), np.ones(n, bool), t[:n],
        F_PX, CX, CY,
    )  # fmt: skip
    np.testing.assert_allclose(still, uv, atol=1e-9)
    assert not m0.any() and np.all(c0 == 0)


def _per_frame(uv, t, readout_axis="rows", row_time_s=ROW_S, sigma_px=0.05):
    """The per-frame path's inputs of noise-free centres ``uv`` (n, N, 2) plus ``sigma_px`` noise:
    (frame_start_model's FrameStart, a solve(points, cov) of the frames, the noisy centres, their cov)."""
    from occjax import locate as L
    from occjax.per_frame_motion import frame_start_model

    rng = np.random.default_rng(11)
    n = len(uv)
    uv = uv + sigma_px * rng.standard_normal(uv.shape)
    mask = np.ones((n, len(LEDS)), bool)
    world = np.broadcast_to(LEDS, (n, len(LEDS), 3)).copy()
    ids = [list(range(len(LEDS)))] * n
    rec = types.SimpleNamespace(
        row_time_s=row_time_s, exposure_s=EXP_S, readout_axis=readout_axis, imu=None,
        leds=[{"id": i, "diameter_m": None} for i in range(len(LEDS))],
        frame_times=lambda: (t[:n], "frame index / fps"),
    )  # fmt: skip
    intr = L.CameraSetup(focal_px=F_PX, cx=CX, cy=CY, distortion=(0.0,) * 5, source="test", focal_prior=None)
    cov = np.broadcast_to(sigma_px**2 * np.eye(2), (n, len(LEDS), 2, 2)).copy()
    no_imu = np.full(n, np.inf)
    solve = lambda points, c: L.solve_frames(points, world, mask, intr, np.zeros((n, 2)), no_imu, "joint", c)
    fixes = solve(uv, cov)
    fs = frame_start_model(rec, np.arange(n), uv, world, mask, ids, intr, fixes, cov, np.zeros((n, 2)), no_imu)
    return fs, solve, uv, cov


def _z_scores(solve, points, cov, C):
    s = solve(points, cov)
    assert all(x == "ok" for x in s["status"])
    return np.abs(s["position"] - C[: len(points)]) / s["sigma"]


def test_per_frame_path_with_the_motion_is_within_its_sigma(walk):
    """locate's per-frame inputs from noisy rolling-shutter centres (0.05 px): the moved model is
    the likelier, and the fixes from the moved centres are within 5 sigma (sigma from the centre
    covariances plus the shift's) on every frame; the same solve of the measured centres is not
    (the test can fail)."""
    R, C, t, uv0, _ = walk
    fs, solve, uv, cov = _per_frame(uv0, t)
    n = len(uv)
    assert fs.preferred and fs.n_compared == n and fs.moved.all()  # the moving camera: the likelier model
    assert np.max(_z_scores(solve, uv, cov, C)) > 10  # the skew, absorbed into the pose, far outside sigma
    assert np.max(_z_scores(solve, fs.points, fs.cov, C)) < 5


def test_a_fix_that_fails_its_check_gives_no_motion(walk):
    """One frame's LED 35 px off (30, -18): its fix fails its model check at the moved centres, so its
    neighbours take their motion from their other neighbours (from the checked fixes again) and
    stay within 5 sigma; its own motion is unknown (per_frame_motion.unknown_motion_cov)."""
    R, C, t, uv0, _ = walk
    bad = 6
    uv1 = uv0.copy()
    uv1[bad, 4] += (30.0, -18.0)
    fs, solve, uv, cov = _per_frame(uv1, t)
    z = _z_scores(solve, fs.points, fs.cov, C)
    others = np.arange(len(uv)) != bad
    assert fs.preferred and not fs.moved[bad] and np.max(z[others]) < 5
    assert fs.motion_unknown[bad] and not fs.motion_unknown[others].any()  # locate: `unverified`, not `ok`
    # the faulty frame itself has no motion: it carries the recording's image-velocity spread
    assert np.trace(fs.cov[bad], axis1=-2, axis2=-1).sum() > 100 * np.trace(cov[bad], axis1=-2, axis2=-1).sum()


def test_a_static_camera_keeps_its_instants():
    """A camera held still (the frames' poses equal, 0.05 px noise): the neighbours' motion is noise,
    the moved model is not the likelier, so locate keeps the frames as instants (unchanged)."""
    n = 12
    R = np.broadcast_to(np.asarray(attitude_to_R_wc(0.05, -0.08, 0.4)).T, (n, 3, 3))
    C = np.broadcast_to([0.1, -0.2, 1.2], (n, 3))
    uv = np.array([[_project(R[i], C[i], P) for P in LEDS] for i in range(n)])
    fs, _, _, _ = _per_frame(uv, np.arange(n) / FPS)
    assert fs.n_compared == n and not fs.preferred
    assert np.median(np.linalg.norm(fs.shift, axis=-1)) < 0.1  # the motion is zero within its sigma


def test_the_read_out_axis_is_the_recordings(walk):
    """The same frames (read out along rows) said to be read out along columns: the LEDs' times are
    those of their columns, the moves fail their checks and the instants stay the likelier; along
    rows the moved centres are near the frame-start images. Without a read-out time nothing moves."""
    R, C, t, uv0, start = walk
    d = lambda fs: np.median(np.linalg.norm(fs.points[:-1] - start[:-1], axis=-1))
    skew = np.median(np.linalg.norm(uv0[:-1] - start[:-1], axis=-1))
    rows, _, _, _ = _per_frame(uv0, t, sigma_px=1e-3)
    cols, _, _, _ = _per_frame(uv0, t, readout_axis="cols", sigma_px=1e-3)
    assert rows.preferred and d(rows) < 0.05 * skew
    assert not cols.preferred and d(cols) > 0.5 * skew
    none, _, _, _ = _per_frame(uv0, t, row_time_s=None, sigma_px=1e-3)
    assert not none.moved.any() and np.all(none.shift == 0)


def test_locate_per_frame_on_the_shipped_recording_is_unchanged(rec, decoded):
    """datasets/default (hand tremor, each frame rendered as an instant): per frame, `auto` keeps the
    instants; positions, sigmas and statuses are those of --motion static."""
    from occjax.locate import locate_recording

    auto = locate_recording(rec, decoded=decoded, per_frame=True)
    static = locate_recording(rec, decoded=decoded, per_frame=True, motion="static")
    assert any("frames solved as instants" in w for w in auto.warnings)
    assert [f["status"] for f in auto.frames] == [f["status"] for f in static.frames]
    for a, b in zip(auto.frames, static.frames, strict=True):
        np.testing.assert_allclose(a["position_m"], b["position_m"], rtol=0, atol=1e-12)
        np.testing.assert_allclose(a["sigma_m"], b["sigma_m"], rtol=1e-12)


def test_a_frame_whose_motion_is_unknown_is_not_ok():
    """locate: a per-frame fix whose centres carry the unknown-motion covariance is `unverified`
    (at that noise its priors decide: an IMU in degrees passed, 1.2-4.1 m off as `ok` on
    paper-walk-1mps); fixes with a known motion, and ones already flagged, keep their status."""
    from occjax.locate import _motion_untested

    sol = {"status": ["ok", "ok", "inconsistent", "ok"]}
    checks = [{"status_reason": None}, {"status_reason": None}, {"status_reason": "x"}, {"status_reason": "y"}]
    msgs = []
    _motion_untested(sol, checks, np.array([False, True, True, True]), msgs)
    assert sol["status"] == ["ok", "unverified", "inconsistent", "unverified"]
    assert checks[1]["status_reason"].startswith("motion untested") and checks[3]["status_reason"].endswith("; y")
    assert checks[0]["status_reason"] is None and checks[2]["status_reason"] == "x"
    assert msgs and msgs[0].startswith("2 frame(s) unverified")


def _imu_in_degrees_walk(leds=(1, 2, 3), n=20, seed=0, sigma_px=0.05, tilt_deg=(1.5, 0.7), rolling=True):
    """A 3-LED rolling-shutter walk whose IMU roll/pitch are given in degrees where radians are
    expected (every instant wrong; vision alone cannot test a 3-LED fix): the per-frame inputs
    (rec, world, mask, ids, intr, uv, cov, imu_rp, imu_sigma, true C) and frame_start_model's result."""
    from occjax import locate as L
    from occjax.per_frame_motion import frame_start_model

    rng = np.random.default_rng(seed)
    R, C = _walk(n + 1, rng, tilt_deg)
    t = np.arange(n + 1) / FPS
    sel = list(leds)
    uv = _rolling_shutter_render(R, C, t, rng, 0.0)[:, sel]
    if not rolling:  # each frame an instant at its start pose
        uv = np.array([[_project(R[i], C[i], P) for P in LEDS[sel]] for i in range(n)])
    uv = uv + sigma_px * rng.standard_normal(uv.shape)
    mask = np.ones(uv.shape[:2], bool)
    world = np.broadcast_to(LEDS[sel], (n, len(sel), 3)).copy()
    ids = [sel] * n
    rec = types.SimpleNamespace(
        row_time_s=ROW_S, exposure_s=EXP_S, readout_axis="rows", imu=None,
        leds=[{"id": i, "diameter_m": None} for i in range(len(LEDS))],
        frame_times=lambda: (t[:n], "frame index / fps"),
    )  # fmt: skip
    intr = L.CameraSetup(focal_px=F_PX, cx=CX, cy=CY, distortion=(0.0,) * 5, source="test", focal_prior=None)
    cov = np.broadcast_to(sigma_px**2 * np.eye(2), (n, len(sel), 2, 2)).copy()
    i = np.arange(n)
    imu_rp = np.stack([tilt_deg[0] * np.sin(i / 2.0), tilt_deg[1] * np.cos(i / 2.5)], -1)  # degrees, read as rad
    imu_sigma = np.full(n, np.deg2rad(0.5))
    fixes = L.solve_frames(uv, world, mask, intr, imu_rp, imu_sigma, "joint", cov)
    fs = frame_start_model(rec, i, uv, world, mask, ids, intr, fixes, cov, imu_rp, imu_sigma)
    return (rec, world, mask, ids, intr, uv, cov, imu_rp, imu_sigma, C[:n]), fs


def test_a_moved_frame_passes_its_check_with_the_motion_it_gives():
    """A frame gives its neighbours their motion only if its own fix passes its check at the moved
    centres (the motion sources are re-chosen until none fails): on a 3-LED walk with the IMU in
    degrees every moved frame (a motion source) passes at its final centres. Before, a frame that
    passed only at the first pass's moves (from failing instants, hundreds of px with a covariance
    to match) stayed a source while its own final fix failed (frames 10, 11, 17 here)."""
    from occjax import locate as L
    from occjax.geometry.check import check_solutions, observations

    (rec, world, mask, ids, intr, uv, cov, imu_rp, imu_sigma, C), fs = _imu_in_degrees_walk()
    s = L.solve_frames(fs.points, world, mask, intr, imu_rp, imu_sigma, "joint", fs.cov)
    o = observations(fs.points, world, mask, fs.cov, imu_rp, imu_sigma, None)
    chk, _ = check_solutions(s["position"], s["rvec"], s["focal"], s["cx"], s["cy"], o, False)
    passed = np.asarray(chk.passed) & (np.asarray(s["status"], dtype=object) == "ok") & ~fs.motion_unknown
    assert fs.moved.any()  # the test has motion sources to check
    assert np.all(passed[fs.moved]), np.flatnonzero(fs.moved & ~passed)


def test_an_imu_in_degrees_is_judged_from_the_frames_that_test_it():
    """The walk as instants (4 LEDs: vision alone tested and passing) with the IMU in degrees: vision
    contradicts it in most frames by far more than a phone's offset, so the per-frame path leaves it
    out (locate.per_frame_imu_gross); in radians, with a 0.5 deg offset, it is kept. With 3 LEDs
    vision alone tests nothing: no judgement."""
    from occjax import locate as L

    (rec, world, mask, ids, intr, uv, cov, imu_rp, imu_sigma, C), _ = _imu_in_degrees_walk((0, 1, 2, 3), rolling=False)
    for rp, gross in ((imu_rp, True), (np.deg2rad(imu_rp) + np.deg2rad(0.5), False)):
        why = L.per_frame_imu_gross(uv, world, mask, rp, imu_sigma, cov, intr)
        assert (why is not None) == gross, why
    three = slice(0, 3)
    assert L.per_frame_imu_gross(uv[:, three], world[:, three], mask[:, three], imu_rp, imu_sigma, cov[:, three], intr) is None

"""LED centres moved to their frame's start (occjax.geometry.frame_start) and the per-frame path that
uses them (occjax.per_frame_motion.frame_start_model), against an independent rolling-shutter render of
points: scipy's Slerp between the frames' poses and cv2.projectPoints."""

import types

import cv2
import numpy as np
import pytest

from occjax.geometry.frame_start import frame_start_points, motion_partners
from occjax.geometry.rotation import attitude_to_R_wc
from occjax.testing.rs_walk import CX, CY, EXP_S, F_PX, FPS, LEDS, ROW_S, H, W, project, rolling_shutter_render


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


def _rolling_shutter_render(R, C, t, rng, sigma_px):
    """Frames 0..n-2: each LED imaged at the pose of its own row time (Slerp / linear between frame
    i and i + 1, the time solved by fixed-point iteration), plus Gaussian noise."""
    uv = rolling_shutter_render(R, C, t, LEDS)
    return uv + sigma_px * rng.standard_normal(uv.shape)


@pytest.fixture(scope="module")
def walk():
    rng = np.random.default_rng(5)
    n = 13
    R, C = _walk(n, rng)
    t = np.arange(n) / FPS
    uv = _rolling_shutter_render(R, C, t, rng, 0.0)
    start = np.array([[project(R[i], C[i], P) for P in LEDS] for i in range(n - 1)])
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
    uv = np.array([[project(R[i], C[i], P) for P in LEDS] for i in range(n)])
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
        uv = np.array([[project(R[i], C[i], P) for P in LEDS[sel]] for i in range(n)])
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


def _locate_inputs(world, mask, ids, uv, cov, imu_rp, C, t):
    """A stand-in recording and decode result of the per-frame inputs, for locate_recording."""
    from occjax.decode import DecodeResult

    n = len(uv)
    frames = [
        {"index": k, "leds": [{"id": int(i), "center_px": uv[k, j].tolist(), "center_cov_px2": cov[k, j].tolist()} for j, i in enumerate(ids[k])]}
        for k in range(n)
    ]  # fmt: skip
    imu = np.rec.fromarrays([np.arange(n), imu_rp[:, 0], imu_rp[:, 1]], names="frame,roll_rad,pitch_rad")
    truth = np.rec.fromarrays([np.arange(n), *C.T], names="frame,x_m,y_m,z_m")
    led_map = {i: LEDS[i].copy() for i in range(len(LEDS))}
    rec = types.SimpleNamespace(
        row_time_s=ROW_S, exposure_s=EXP_S, readout_axis="rows", imu=imu, truth=truth, width=W, height=H,
        camera={"fx": F_PX, "cx": CX, "cy": CY}, leds=[{"id": i, "diameter_m": None} for i in led_map],
        led_positions=lambda: led_map, frame_times=lambda: (t[:n], "frame index / fps"),
    )  # fmt: skip
    return rec, DecodeResult(frames, [], [], [], {})


def test_no_frame_of_a_3_led_walk_with_the_imu_in_degrees_is_ok_far_off():
    """locate --per-frame on the 3-LED walk with the IMU in degrees: neighbouring fixes that are each
    other's only motion sources (frames 12-14: shifts up to 1.6e3 px with a covariance of that size)
    no longer pass as `ok` (before: 3 frames `ok` 0.90 / 1.03 / 2.02 m off at sigma <= 0.14 m): their
    velocities disagree (chi2 117 for 6 dof), and with one frame of motion sources on both sides the
    recording cannot say which velocity changes a camera has: their motion is untested (`unverified`)."""
    from occjax.locate import locate_recording

    (rec0, world, mask, ids, intr, uv, cov, imu_rp, imu_sigma, C), _ = _imu_in_degrees_walk()
    rec, dec = _locate_inputs(world, mask, ids, uv, cov, imu_rp, C, np.arange(len(uv) + 1) / FPS)
    res = locate_recording(rec, decoded=dec, per_frame=True)
    far = [
        (f["index"], round(f["error_m"], 3))
        for f in res.frames
        if f["status"] == "ok" and f["error_m"] > max(5 * np.linalg.norm(f["sigma_m"]), 0.02)
    ]
    assert not far, far
    why = {f["index"]: f["status_reason"] for f in res.frames if f["status"] == "unverified"}
    for k in (12, 13, 14):  # the frames `ok` far off before: the velocity test decided
        assert "frame(s) have motion sources on both sides" in why[k], why.get(k)


def _fs(t, sources, gyro=None, moved=None):
    F = len(t)
    return types.SimpleNamespace(
        t_s=np.asarray(t, float), sources=np.asarray(sources, bool), gyro_on=gyro,
        moved=np.ones(F, bool) if moved is None else moved, motion_unknown=np.zeros(F, bool),
    )  # fmt: skip


def test_motion_tested_against_closed_form_velocities():
    """per_frame_motion.motion_tested on poses of known motion: constant velocity (1 m/s, 0.5 rad/s
    about z) with 1 cm / 0.2 deg pose noise passes with chi2 ~ chi-square(6) (mean within 4
    standard errors over 400 frames) and the velocity change equals the closed form; a frame 0.2 m off
    fails the test at its own frame and makes its one-sided neighbours untested; the ends of a run
    are tested through their neighbour's two-sided test; an isolated pair (each the other's only
    source) is tested against a nearby tested velocity, untested without one; fewer than 12
    two-sided frames test nothing; with a gyroscope only the 3 position dof are tested."""
    from occjax.geometry.rotation import so3_exp_np, so3_log_np
    from occjax.per_frame_motion import motion_tested

    rng = np.random.default_rng(3)
    F, dt, sp, sr = 400, 1 / 30, 0.01, np.deg2rad(0.2)
    t = np.arange(F) * dt
    R0 = np.asarray(attitude_to_R_wc(0.02, -0.03, 0.4)).T
    R = np.stack([so3_exp_np(np.array([0.0, 0.0, 0.5 * tk])) @ R0 for tk in t])
    C = np.stack([np.array([1.0, 0.2, 0.0]) * tk + [0, 0, 1.2] for tk in t])
    Rn = np.stack([so3_exp_np(sr * rng.standard_normal(3)) @ r for r in R])  # R = exp(d) R_hat
    Cn = C + sp * rng.standard_normal(C.shape)
    rvec = np.stack([so3_log_np(r) for r in Rn])
    cov = np.broadcast_to(np.diag([sr**2] * 3 + [sp**2] * 3), (F, 6, 6)).copy()
    mt = motion_tested(_fs(t, np.ones(F, bool)), rvec, Cn, cov)
    inner = np.arange(1, F - 1)
    assert np.all(mt.dof[inner] == 6) and np.isnan(mt.chi2[[0, F - 1]]).all()
    apart = inner[::3]  # statistics three frames apart share no fix: independent
    mean, se = mt.chi2[apart].mean(), np.sqrt(2 * 6 / apart.size)
    assert abs(mean - 6) < 4 * se, mean
    assert mt.tested[0] and mt.tested[-1] and mt.partner[0] == 1 and mt.partner[-1] == F - 2
    assert np.mean(mt.tested) > 0.99
    # one fix 0.2 m off (20 sigma): its own velocities disagree, and so do its neighbours'
    bad = 50
    C2 = Cn.copy()
    C2[bad, 0] += 0.2
    mt2 = motion_tested(_fs(t, np.ones(F, bool)), rvec, C2, cov)
    assert not mt2.tested[bad] and not mt2.tested[bad - 1] and not mt2.tested[bad + 1]
    assert mt2.reason[bad].startswith("motion untested: the velocities")
    # closed form: v_f - v_b at `bad` is -2 * 0.2 m / dt along x, variance 6 sp^2 / dt^2:
    # chi2 = 0.16 / (6 sp^2) = 267, plus chi-square(6) noise and a cross term of sd 2 sqrt(267) = 33
    assert abs(mt2.chi2[bad] - 0.16 / (6 * sp**2)) < 5 * 33, mt2.chi2[bad]
    # sources with gaps: run ends tested through their two-sided neighbour; an isolated pair
    # (101, 102) tested against the velocity 3 intervals away; one (210, 211) 12 intervals from any
    # tested velocity is untested
    src = np.ones(F, bool)
    src[[100, 103, 104, 107]] = False
    src[200:210] = src[212:222] = False
    mt3 = motion_tested(_fs(t, src), rvec, Cn, cov)
    assert mt3.tested[[99, 105, 106, 108, 199]].all() and mt3.partner[99] == 98 and mt3.partner[199] == 198
    assert mt3.tested[101] and mt3.tested[102] and mt3.dof[101] == 6
    assert not mt3.tested[210] and not mt3.tested[211] and mt3.reason[210].endswith("the other's only source)")
    # fewer than MIN_VELOCITY_CHANGES two-sided frames: the recording's velocity changes are unknown
    few = motion_tested(_fs(t[:12], np.ones(12, bool)), rvec[:12], Cn[:12], cov[:12])
    assert few.Q is None and not few.tested.any() and "too few" in few.reason[5]
    # a gyroscope gives the rotation: a rotation error alone is not tested, a position error is
    R4 = rvec.copy()
    R4[bad] = so3_log_np(so3_exp_np(np.array([0.0, 0.05, 0.0])) @ Rn[bad])
    gyro = np.ones(F, bool)
    assert motion_tested(_fs(t, np.ones(F, bool), gyro), R4, Cn, cov).tested[bad]
    assert not motion_tested(_fs(t, np.ones(F, bool)), R4, Cn, cov).tested[bad]
    assert motion_tested(_fs(t, np.ones(F, bool), gyro), R4, Cn, cov).dof[bad] == 3
    assert not motion_tested(_fs(t, np.ones(F, bool), gyro), rvec, C2, cov).tested[bad]

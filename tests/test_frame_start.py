"""LED centres moved to their frame's start (occjax.geometry.frame_start) and the per-frame path that
uses them (occjax.locate.frame_start_inputs), against an independent rolling-shutter render of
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


def _walk(n, rng):
    """n frame-start poses (R world->camera (n, 3, 3), C (n, 3)): ~1 m/s, jittered angular rate."""
    C = np.zeros((n, 3))
    C[:, 0] = np.linspace(-0.6, 0.6, n) + 0.01 * rng.standard_normal(n)
    C[:, 1] = 0.2 * np.sin(np.arange(n) / 3.0)
    C[:, 2] = 1.2 + 0.02 * rng.standard_normal(n)
    R = np.empty((n, 3, 3))
    for i in range(n):
        roll, pitch, yaw = np.deg2rad([2.0 * np.sin(i / 2.0), 3.0 * np.cos(i / 2.5), 10.0 + 2.0 * i])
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


def test_per_frame_path_with_the_motion_is_within_its_sigma(walk):
    """locate's per-frame inputs from noisy rolling-shutter centres (0.05 px): the fixes from the
    moved centres are within 5 sigma (sigma from the centre covariances plus the shift's) on every
    frame; the same solve of the measured centres is not (the test can fail)."""
    from occjax import locate as L

    R, C, t, uv0, _ = walk
    rng = np.random.default_rng(11)
    n = len(uv0)
    uv = uv0 + 0.05 * rng.standard_normal(uv0.shape)
    mask = np.ones((n, len(LEDS)), bool)
    world = np.broadcast_to(LEDS, (n, len(LEDS), 3)).copy()
    ids = [list(range(len(LEDS)))] * n
    rec = types.SimpleNamespace(
        row_time_s=ROW_S, exposure_s=EXP_S, readout_axis="rows", imu=None,
        leds=[{"id": i, "diameter_m": None} for i in range(len(LEDS))],
        frame_times=lambda: (t, "frame index / fps"),
    )  # fmt: skip
    intr = L.CameraSetup(focal_px=F_PX, cx=CX, cy=CY, distortion=(0.0,) * 5, source="test", focal_prior=None)
    cov = np.broadcast_to(0.05**2 * np.eye(2), (n, len(LEDS), 2, 2)).copy()
    no_imu = np.full(n, np.inf)
    msgs = []
    fixes = L.solve_frames(uv, world, mask, intr, np.zeros((n, 2)), no_imu, "joint", cov)
    P, noise = L.frame_start_inputs(rec, np.arange(n), uv, world, mask, ids, intr, fixes, cov, msgs)
    assert msgs and "moved to the frame start" in msgs[0]

    def z_scores(points, c):
        s = L.solve_frames(points, world, mask, intr, np.zeros((n, 2)), no_imu, "joint", c)
        assert all(x == "ok" for x in s["status"])
        return np.abs(s["position"] - C[:n]) / s["sigma"]

    assert np.max(z_scores(uv, cov)) > 10  # the skew, absorbed into the pose, far outside sigma
    assert np.max(z_scores(P, noise)) < 5

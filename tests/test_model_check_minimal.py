"""Minimal-set seeds and consensus sets (occjax.geometry.minimal) against OpenCV and numpy, and
their use by the model check: a frame with three wrong LEDs is repaired (issue 12 item 4)."""

import cv2
import jax
import numpy as np
import pytest

from occjax.geometry.camera import pinhole, project
from occjax.geometry.check import observations
from occjax.geometry.minimal import bearings_of, consensus_sets, p3p, quartic_roots, well_posed
from occjax.geometry.rotation import pose_from_attitude, so3_exp
from occjax.locate import Intrinsics, solve_frames
from occjax.model_check import check_and_repair

F, CX, CY, SIGMA_PX, SIGMA_IMU = 900.0, 639.5, 359.5, 0.3, np.deg2rad(0.5)
AREA = 1280.0 * 720.0


def test_quartic_roots_match_numpy():
    rng = np.random.default_rng(0)
    for _ in range(20):
        k = rng.normal(size=5)
        got, want = np.asarray(jax.jit(quartic_roots)(k)), np.roots(k)
        assert np.max(np.min(np.abs(got[:, None] - want[None]), 0)) < 1e-9
        assert np.max(np.min(np.abs(got[:, None] - want[None]), 1)) < 1e-9


def test_p3p_finds_every_opencv_solution_and_the_truth():
    rng = np.random.default_rng(1)
    K = np.array([[F, 0, CX], [0, F, CY], [0, 0, 1.0]])
    tested = 0
    for _ in range(30):
        world = np.c_[rng.uniform(-1, 1, (3, 2)), 2.5 + rng.normal(0, 0.05, 3)]
        C = np.r_[rng.uniform(-0.5, 0.5, 2), rng.uniform(0, 1)]
        R = np.asarray(so3_exp(np.r_[rng.normal(0, 0.3, 2), rng.uniform(-3, 3)]))
        Xc = (world - C) @ R.T
        uv = F * Xc[:, :2] / Xc[:, 2:] + [CX, CY]
        b = bearings_of(uv, np.asarray(F), np.asarray(CX), np.asarray(CY))
        Rs, Cs, ok = (np.asarray(a) for a in jax.jit(p3p)(b, world))
        n, rvecs, tvecs = cv2.solveP3P(world.reshape(-1, 1, 3), uv.reshape(-1, 1, 2), K, None, cv2.SOLVEPNP_P3P)
        assert ok.sum() == n
        ours = Cs[ok]
        assert np.min(np.linalg.norm(ours - C, axis=1)) < 1e-6
        for rv, tv in zip(rvecs, tvecs, strict=True):
            Rc = cv2.Rodrigues(rv)[0]
            j = np.argmin(np.linalg.norm(ours - (-Rc.T @ tv).ravel(), axis=1))
            assert np.linalg.norm(ours[j] - (-Rc.T @ tv).ravel()) < 1e-5
            np.testing.assert_allclose(Rs[ok][j], Rc, atol=1e-6)
        tested += 1
    assert tested == 30


def test_nearly_collinear_minimal_sets_are_not_well_posed():
    line = np.array([[[0, 0, 3.0], [1, 0, 3.0], [2, 0.01, 3.0]]])
    tri = np.array([[[0, 0, 3.0], [1, 0, 3.0], [0.5, 0.8, 3.0]]])
    assert not well_posed(line)[0] and well_posed(tri)[0]
    quad = np.array([[[0, 0, 3.0], [1, 0, 3.0], [2, 0, 3.0], [0, 1, 3.0]]])  # three of four on a line
    assert not well_posed(quad)[0]


def _grid_frames(rng, n_frames, n_bad, shift_m=0.3):
    """n_frames views of a 4 x 2 ceiling grid (2.8 m) from 1 m, tilted up to ~10 deg; n_bad LEDs per
    frame moved ``shift_m`` in the map. Returns uv, world (as mapped), mask, imu, imu sigma, truth C, bad."""
    gx, gy = np.meshgrid(np.arange(4) * 0.8 - 1.2, np.arange(2) * 0.8 - 0.4)
    leds = np.c_[gx.ravel(), gy.ravel(), np.full(8, 2.8)]
    C = np.c_[rng.uniform(-0.3, 0.3, (n_frames, 2)), np.ones(n_frames)]
    roll, pitch, yaw = rng.normal(0, 0.1, n_frames), rng.normal(0, 0.1, n_frames), rng.uniform(-3, 3, n_frames)
    rv, tv = pose_from_attitude(C, roll, pitch, yaw)
    L = np.broadcast_to(leds, (n_frames, 8, 3))
    uv = np.asarray(jax.vmap(lambda L, r, t: project(L, r, t, pinhole(F, CX, CY)))(L, rv, tv))
    uv = uv + rng.normal(0, SIGMA_PX, uv.shape)
    world, bad = L.copy(), np.zeros((n_frames, 8), bool)
    for k in range(n_frames):
        b = rng.choice(8, n_bad, replace=False)
        ang = rng.uniform(0, 2 * np.pi, n_bad)
        world[k, b, :2] += shift_m * np.c_[np.cos(ang), np.sin(ang)]
        bad[k, b] = True
    imu = np.c_[roll, pitch] + rng.normal(0, SIGMA_IMU, (n_frames, 2))
    return uv, world, np.ones((n_frames, 8), bool), imu, np.full(n_frames, SIGMA_IMU), C, bad


@pytest.mark.parametrize("estimate_focal", [False, True])
def test_the_best_consensus_set_is_the_frames_inliers(estimate_focal):
    rng = np.random.default_rng(2)
    uv, world, mask, imu, isig, _, bad = _grid_frames(rng, 6, 3)
    obs = observations(uv, world, mask, SIGMA_PX, imu, np.full(6, np.inf))
    rows, masks, _ = consensus_sets(
        obs,
        np.arange(6),
        np.full(6, F),
        np.full(6, CX),
        np.full(6, CY),
        estimate_focal=estimate_focal,
        image_area_px2=AREA,
    )
    best = {int(r): m for r, m in zip(rows[::-1], masks[::-1], strict=True)}  # first (best) per frame wins
    # with 5 inliers on a 4 x 2 grid a frame may have no 4-subset without three collinear LEDs
    assert len(best) >= (6 if not estimate_focal else 4)
    for k, m in best.items():
        np.testing.assert_array_equal(m, ~bad[k])


def test_three_moved_leds_are_repaired_by_a_consensus_set():
    rng = np.random.default_rng(3)
    uv, world, mask, imu, isig, C, bad = _grid_frames(rng, 4, 3)
    intr = Intrinsics(F, CX, CY, "test")
    solve = lambda P, W, M, RP, SG, sigma, free_focal=False: solve_frames(P, W, M, intr, RP, SG, pixel_sigma=sigma)
    sol = solve(uv, world, mask, imu, isig, SIGMA_PX)
    ids = [list(range(8))] * 4
    out = check_and_repair(
        sol, uv, world, mask, ids, imu, isig, solve=solve, pixel_sigma=SIGMA_PX,
        estimate_focal=False, position_only=False, image_area_px2=AREA,
    )  # fmt: skip
    for k, fields in enumerate(out):
        assert sol["status"][k] == "ok", fields
        assert sorted(r["id"] for r in fields["rejected_leds"]) == sorted(np.flatnonzero(bad[k]).tolist())
        assert "consensus" in fields["rejected_leds"][0]["reason"]
        err = np.linalg.norm(sol["position"][k] - C[k])
        assert err < max(5 * np.linalg.norm(sol["sigma"][k]), 0.02)

"""Frames whose own LEDs do not determine their pose, in the recording model without an IMU.

Three collinear LEDs leave the rotation about their line free: that frame's diagonal block is
singular, its block Cholesky NaN, and the NaN runs through every later block and the Schur
complement into every frame's covariance (independent-720p without imu.csv: 60 of 60 frames
``nonfinite``, from one frame whose fourth LED the w-test rejected). Such a frame is set aside
before the joint solve; the others keep finite covariances that cover the truth."""

import numpy as np

from occjax.geometry.recording import solve_recording
from occjax.geometry.rotation import so3_exp_np
from occjax.geometry.status import Status

F, N = 16, 5
FOCAL, CX, CY = 1100.0, 640.0, 360.0
SIGMA = 0.03  # px
# the middle three are collinear: (-0.6, -0.3), (0, 0), (0.6, 0.3)
LEDS = np.array([[-0.6, -0.3, 3.2], [0.0, 0.0, 3.2], [0.6, 0.3, 3.2], [0.55, -0.35, 3.2], [-0.5, 0.4, 3.2]])
COLLINEAR = [0, 1, 2]


def _recording(seed=0):
    """F frames of a hand-held camera 2.2 m below the LEDs, looking up (world->camera R = exp(r))."""
    rng = np.random.default_rng(seed)
    rvec = rng.normal(0, 0.02, (F, 3))
    C = np.array([0.1, 0.05, 1.0]) + rng.normal(0, 0.01, (F, 3))
    R = so3_exp_np(rvec)
    Xc = np.einsum("fij,fnj->fni", R, LEDS[None] - C[:, None])
    uv = FOCAL * Xc[..., :2] / Xc[..., 2:] + np.array([CX, CY]) + rng.normal(0, SIGMA, (F, N, 2))
    return R, C, uv


def _solve(uv, mask, R, C):
    cov = np.broadcast_to(SIGMA**2 * np.eye(2), (F, N, 2, 2))
    world = np.broadcast_to(LEDS, (F, N, 3))
    return solve_recording(
        uv, cov, world, mask, R0=R, C0=C, t_s=np.arange(F) / 30.0, focal_px=FOCAL, cx=CX, cy=CY, motion="static"
    )


def _check_the_others(sol, C, out):
    others = np.setdiff1d(np.arange(F), out)
    assert np.all(sol.status[others] == Status.ok), sol.status
    assert np.all(np.isfinite(sol.cov_pose[others]))
    z = (sol.position_m[others] - C[others]) / sol.sigma_position_m[others]
    assert np.mean(np.abs(z) < 1.96) > 0.85 and np.max(np.abs(z)) < 5, z
    assert 0.7 < sol.pixel_factor < 1.4


def test_a_frame_of_three_collinear_leds_is_set_aside():
    R, C, uv = _recording()
    mask = np.ones((F, N), bool)
    mask[6] = False
    mask[6, COLLINEAR] = True
    sol = _solve(uv, mask, R, C)
    assert sol.status[6] == Status.ill_conditioned and sol.set_aside[6] and sol.set_aside.sum() == 1
    _check_the_others(sol, C, [6])


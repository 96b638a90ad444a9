"""A fix whose own LEDs leave part of its pose free (3 LEDs on a line: the smoothed recording model
fixes the rotation about the line through the neighbouring frames) is `untestable`, not `ok`:
its one degree of freedom tests only that the three images are collinear (docs/recording-model.md,
"the 3-LED tail")."""

import numpy as np

from occjax.geometry.check import check_solutions, observations
from occjax.geometry.rotation import so3_exp_np, so3_log_np
from occjax.locate import CameraSetup, solve_frames
from occjax.model_check import check_and_repair

F, CX, CY, SIGMA_PX = 900.0, 639.5, 359.5, 0.05
AREA = 1280.0 * 720.0


def _frames():
    """Three frames under a ceiling 2.5 m up: 3 LEDs on a line, 3 LEDs in a triangle, 4 LEDs; exact
    images (truth poses) with SIGMA_PX noise."""
    rng = np.random.default_rng(7)
    sets = [
        [(-0.6, -0.3), (0.0, 0.0), (0.6, 0.3)],  # on a line
        [(-0.6, -0.3), (0.5, -0.2), (0.0, 0.5)],
        [(-0.6, -0.3), (0.5, -0.2), (0.0, 0.5), (0.4, 0.45)],
    ]
    n = 4
    world = np.zeros((3, n, 3))
    mask = np.zeros((3, n), bool)
    uv = np.zeros((3, n, 2))
    C = np.array([[0.1, -0.05, 0.0], [0.0, 0.1, 0.05], [-0.1, 0.0, 0.0]])
    rv = np.array([[np.pi + 0.03, 0.02, 0.3], [np.pi - 0.02, 0.01, -0.2], [np.pi, -0.03, 1.0]])
    R = so3_exp_np(rv)  # world -> camera, looking up
    for k, s in enumerate(sets):
        world[k, : len(s)] = np.c_[np.asarray(s), np.full(len(s), 2.5)]
        mask[k, : len(s)] = True
        Xc = (world[k] - C[k]) @ R[k].T
        uv[k] = F * Xc[:, :2] / Xc[:, 2:3] + [CX, CY] + SIGMA_PX * rng.normal(size=(n, 2))
    uv = np.where(mask[..., None], uv, 0.0)
    return uv, world, mask, C, R


def test_collinear_leds_leave_one_parameter_free():
    uv, world, mask, C, R = _frames()
    obs = observations(uv, world, mask, SIGMA_PX, np.zeros((3, 2)), np.full(3, np.inf))
    chk, _ = check_solutions(C, so3_log_np(R), np.full(3, F), np.full(3, CX), np.full(3, CY), obs)
    # a line of points and the camera centre span a plane: the rotation about the line is free
    # (rank 5 of 6), the triangle and the 4 LEDs determine the pose (rank 6)
    np.testing.assert_array_equal(chk.undetermined, [1, 0, 0])
    np.testing.assert_array_equal(chk.dof, [1, 0, 2])


def test_collinear_frame_determined_elsewhere_is_untestable():
    """The fixes given as `ok` (as the smoothed recording model gives them: the truth): the
    collinear frame passes its one-dof test but cannot test its fix, so it is `untestable`, with
    the triangle (dof 0); the 4-LED frame stays `ok`."""
    uv, world, mask, C, R = _frames()
    intr = CameraSetup(F, CX, CY, "test")
    solve = lambda P, W, M, RP, SG, sigma, free_focal=False: solve_frames(P, W, M, intr, RP, SG, pixel_sigma=sigma)
    sol = {
        "position": C.copy(),
        "sigma": np.full((3, 3), 1e-3),
        "focal": np.full(3, F),
        "cx": np.full(3, CX),
        "cy": np.full(3, CY),
        "rvec": so3_log_np(R),
        "rms": np.full(3, np.nan),
        "status": np.array(["ok"] * 3, dtype=object),
    }
    ids = [list(range(int(m.sum()))) for m in mask]
    out = check_and_repair(
        sol, uv, world, mask, ids, np.zeros((3, 2)), np.full(3, np.inf), solve=solve, pixel_sigma=SIGMA_PX,
        estimate_focal=False, position_only=False, image_area_px2=AREA,
    )  # fmt: skip
    assert list(sol["status"]) == ["untestable", "untestable", "ok"], [f["status_reason"] for f in out]
    assert "line" in out[0]["status_reason"] and out[0]["dof"] == 1

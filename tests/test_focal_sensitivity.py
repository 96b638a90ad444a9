"""dC/df of a fix at a fixed focal length from derivatives at the solution
(occjax.geometry.focal_sensitivity) against the independent references: every fix re-solved at
F (1 +- 1e-3) (central difference, focal_check.finite_difference), the free-focal solve's own
focal sigma, and the closed form of the f / depth degeneracy of a level camera."""

import copy
import dataclasses

import numpy as np
import pytest

from occjax import focal_check
from occjax.locate import frames_to_arrays, imu_priors, locate_recording, resolve_intrinsics, solve_frames

F_TRUE = 650.0
SIGMA = 0.3


def _arrays(rec, dec):
    idx, pts, world, mask, _ = frames_to_arrays(dec.frames, rec.led_positions())
    rp, sg = imu_priors(rec, idx)
    return pts, world, mask, rp, sg


def _reference(intr, method, variant):
    def solve(P, W, M, RP, SG, s, focal):
        if focal is None:
            return solve_frames(P, W, M, dataclasses.replace(intr, focal_px=None), RP, SG, "joint", s)
        return solve_frames(P, W, M, dataclasses.replace(intr, focal_px=float(focal)), RP, SG, method, s, variant)

    return solve


def _rel(a, b):
    return np.linalg.norm(a - b, axis=1) / np.linalg.norm(b, axis=1)


@pytest.mark.parametrize("scene", ["default", "tilted"])
@pytest.mark.parametrize("method, variant", [("joint", "paper"), ("paper", "rectified")])
def test_derivative_at_the_fix_equals_the_re_solved_difference(rec, decoded, tilted, scene, method, variant):
    r, dec = (rec, decoded) if scene == "default" else tilted
    pts, world, mask, rp, sg = _arrays(r, dec)
    intr = resolve_intrinsics(r, F_TRUE)
    sol = solve_frames(pts, world, mask, intr, rp, sg, method, SIGMA, variant)
    g_fd, s_fd = focal_check.finite_difference(
        _reference(intr, method, variant), pts, world, mask, rp, sg, SIGMA, F_TRUE
    )
    g, s = focal_check.focal_dependence(
        sol, pts, world, mask, rp, sg, SIGMA, F_TRUE, intr.lens, variant if method == "paper" else None
    )
    assert np.isfinite(g_fd).all() and np.isfinite(g).all()
    assert np.max(_rel(g, g_fd)) < 1e-3
    # the frame's own measurement of f: the free-focal solve's sigma where it measures f (tilted),
    # and the same decision (confirmed or not by the image) everywhere
    prior = focal_check.FOCAL_PRIOR_REL * F_TRUE
    assert np.array_equal(s <= focal_check.CONFIRM_FRACTION * prior, s_fd <= focal_check.CONFIRM_FRACTION * prior)
    if scene == "tilted":
        assert np.all(np.abs(s / s_fd - 1) < 0.05)


def test_level_camera_depth_moves_as_the_closed_form(rec, decoded):
    """datasets/default is a near-level camera: the image fixes f / depth, so d depth / d f = depth / f."""
    pts, world, mask, rp, sg = _arrays(rec, decoded)
    for F in (F_TRUE, 3 * F_TRUE):
        intr = resolve_intrinsics(rec, F)
        sol = solve_frames(pts, world, mask, intr, rp, sg, "joint", SIGMA)
        g, _ = focal_check.focal_dependence(sol, pts, world, mask, rp, sg, SIGMA, F)
        depth = np.mean([led["position_m"][2] for led in rec.leds]) - sol["position"][:, 2]
        np.testing.assert_allclose(-g[:, 2], depth / F, rtol=0.02)


def test_gauss_newton_form_leaves_out_the_residual_curvature(rec, decoded):
    """The Gauss-Newton form -(J^T J)^-1 J^T dr/df is close but not equal: the exact (Newton)
    form is what matches the re-solved difference."""
    from occjax.geometry.check import observations
    from occjax.geometry.focal_sensitivity import focal_sensitivity

    pts, world, mask, rp, sg = _arrays(rec, decoded)
    intr = resolve_intrinsics(rec, F_TRUE)
    sol = solve_frames(pts, world, mask, intr, rp, sg, "joint", SIGMA)
    out = focal_sensitivity(
        sol["position"], sol["rvec"], F_TRUE, sol["cx"], sol["cy"], observations(pts, world, mask, SIGMA, rp, sg)
    )
    rel = _rel(out["g_gauss_newton"], out["g"])
    assert np.median(rel) < 1e-2 and np.max(rel) > 1e-5


def test_recording_model_uses_the_derivative_at_its_own_poses(rec, decoded, monkeypatch):
    """locate's default (recording model) with an untested --focal-px: the derivative at the
    recording's poses equals the old re-solve of each frame's kept LEDs at F (1 +- 1e-3)."""
    seen = {}
    inner = focal_check.focal_dependence

    def spy(*args, **kw):
        seen["args"] = args
        return inner(*args, **kw)

    monkeypatch.setattr(focal_check, "focal_dependence", spy)
    r = copy.deepcopy(rec)
    r.camera = {k: v for k, v in r.camera.items() if k not in ("fx", "fy")}
    res = locate_recording(r, decoded=decoded, focal_px=F_TRUE)
    assert res.recording is not None and not res.recording.get("set_aside")
    sol, pts, world, mask, rp, sg, noise, F, lens, _ = seen["args"]
    g, _ = inner(sol, pts, world, mask, rp, sg, noise, F, lens)
    g_fd, _ = focal_check.finite_difference(
        _reference(resolve_intrinsics(r, F), "joint", "paper"), pts, world, mask, rp, sg, noise, F
    )
    assert np.max(_rel(g, g_fd)) < 1e-3
    shown = [f for f in res.frames if f["status"] == "unverified"]
    assert len(shown) >= 30

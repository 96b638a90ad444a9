"""The smoothed recording model (``solve_recording(..., smooth=True)``, ``occjax locate --smooth``):
each frame's velocities are estimated with its pose, a constant-velocity prior links consecutive
frames (occjax.geometry.smooth_prior), its process noise estimated from the data.

- the prior's whitened residual against the white-noise-acceleration model's covariance from the
  matrix exponential (van Loan 1978), independent of the closed-form Cholesky factor it uses;
- a synthetic walk without an IMU (the simulator's paper-walk camera at 1 m/s, 30 ms read-out, its
  rendered rim-ellipse centres plus known noise): frames with three LEDs of the 3x3 lattice, which
  the unsmoothed rolling-shutter model fits 0.1 m off at a ~1 mm sigma (fails before), come out
  within their intervals."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg
from scipy.spatial.transform import Rotation

from occjax.geometry import smooth_prior as sm
from occjax.geometry.status import Status


def _wna_cov(dt, q):
    """Covariance (6, 6) of [p (3), v (3)] after dt under white-noise acceleration of density q,
    by van Loan's matrix exponential (no closed form used)."""
    Fm = np.zeros((6, 6))
    Fm[:3, 3:] = np.eye(3)
    G = np.zeros((6, 3))
    G[3:] = np.eye(3)
    M = np.zeros((12, 12))
    M[:6, :6] = -Fm
    M[:6, 6:] = q * G @ G.T
    M[6:, 6:] = Fm.T
    E = scipy.linalg.expm(M * dt)
    Phi_T = E[6:, 6:]
    return Phi_T.T @ E[:6, 6:]


def test_prior_residual_is_the_white_noise_acceleration_density():
    jax.config.update("jax_enable_x64", True)
    rng = np.random.default_rng(1)
    for _ in range(5):
        dt = rng.uniform(0.01, 0.2)
        qp, qr = rng.uniform(0.05, 5.0, 2)
        R0i = Rotation.random(random_state=rng).as_matrix()
        R0n = Rotation.from_rotvec(rng.normal(0, 0.05, 3)).as_matrix() @ R0i
        xi, xn = rng.normal(0, 0.3, 12), rng.normal(0, 0.3, 12)
        xi[:3] *= 0.1
        xn[:3] *= 0.1
        r = np.asarray(
            sm.cv_residuals(jnp.asarray(xi), jnp.asarray(xn), jnp.asarray(R0i), jnp.asarray(R0n), dt,
                            jnp.asarray(1 / np.sqrt([qp, qp, qr, qr])))
        )  # fmt: skip
        # the same errors, independently: positions, velocities; rotations by scipy
        e_p = xn[3:6] - xi[3:6] - dt * xi[9:12]
        e_v = xn[9:12] - xi[9:12]
        Ri = Rotation.from_rotvec(xi[:3]).as_matrix() @ R0i
        Rn = Rotation.from_rotvec(xn[:3]).as_matrix() @ R0n
        e_r = Rotation.from_matrix(Rn @ Ri.T).as_rotvec() + dt * xi[6:9]
        e_w = Ri @ Rn.T @ xn[6:9] - xi[6:9]
        for e, q, rows in ((np.r_[e_p, e_v], qp, r[:6]), (np.r_[e_r, e_w], qr, r[6:])):
            Q = _wna_cov(dt, q)
            np.testing.assert_allclose(rows @ rows, e @ np.linalg.solve(Q, e), rtol=1e-9)
        # no link: no rows
        assert not np.any(np.asarray(sm.cv_residuals(jnp.asarray(xi), jnp.asarray(xn), R0i, R0n, 0.0, jnp.ones(4))))


def test_constant_velocity_motion_has_no_displacement_residual():
    """A camera moving at its state's velocities leaves r1 = 0; only a velocity change shows (r2)."""
    dt = 0.05
    w, v = np.array([0.2, -0.1, 0.3]), np.array([0.8, -0.4, 0.1])
    R0 = Rotation.from_rotvec([0.1, 0.2, -0.3]).as_matrix()
    xi = np.r_[np.zeros(3), [0.1, 0.2, 1.3], w, v]
    Rn = Rotation.from_rotvec(-w * dt).as_matrix() @ R0  # R' = -[w] R, camera axes
    xn = np.r_[np.zeros(3), xi[3:6] + dt * v, w, v + 0.1]
    r = np.asarray(sm.cv_residuals(jnp.asarray(xi), jnp.asarray(xn), R0, Rn, dt, jnp.ones(4)))
    np.testing.assert_allclose(r[[0, 1, 2, 6, 7, 8, 9, 10, 11]], 0.0, atol=1e-9)
    np.testing.assert_allclose(r[3:6], 2 * 0.1 / np.sqrt(dt), rtol=1e-9)


@pytest.fixture(scope="module")
def walk():
    """40 frames of the paper-walk camera at 1 m/s rms with a 30 ms read-out (12 of them see 3 LEDs
    of the lattice, 2 see 2), no IMU; the shapes of tests/test_recording_model.py's walk (its
    compiled programs serve the unsmoothed fit)."""
    from occjax.geometry.recording import solve_recording
    from occjax.geometry.rotation import so3_exp
    from occjax.geometry.solve import solve_batch
    from occjax.sim import trajectory as T
    from occjax.sim.scenarios import HAND_Z, get_scenario
    from occjax.sim.simulation import Simulation
    from occjax.testing.sim_truth import outline_observations

    s = get_scenario("paper-walk")
    DEG = np.pi / 180
    # the scenario of scripts/recording_model_data.walk_1mps
    sc = dataclasses.replace(
        s, name="paper-walk-1mps", camera=dataclasses.replace(s.camera, row_time_s=50e-6),
        trajectory=lambda n, fps, rng: T.walk(n, fps, ((-0.8, 0.8), (-0.8, 0.8)), HAND_Z, 1.0, 3 * DEG, rng),
    )  # fmt: skip
    n, sl, sig = 40, slice(0, 40), 0.05
    sim = Simulation(sc, n_frames=n, seed=3)
    cam = sim.camera
    obs = outline_observations(sim, n, 8)
    uv, world, mask, radius = (obs[k][sl] for k in ("uv", "world", "mask", "radius"))
    uv = uv + sig * np.random.default_rng(3).normal(0, 1, uv.shape)
    init = solve_batch(uv, world, mask, focal_px=cam.fx, pixel_sigma=sig, cx=cam.cx, cy=cam.cy)
    common = dict(
        radius_m=radius, R0=np.asarray(so3_exp(jnp.asarray(init.rvec))), C0=np.nan_to_num(np.asarray(init.position_m)),
        t_s=sim.t_frames[sl], focal_px=cam.fx, cx=cam.cx, cy=cam.cy, readout_axis=cam.readout_axis,
        row_time_s=cam.row_time_s, exposure_s=cam.exposure_s,
    )  # fmt: skip
    cov = np.broadcast_to(sig**2 * np.eye(2), uv.shape[:2] + (2, 2))
    sols = {
        "rolling_shutter": solve_recording(uv, cov, world, mask, **common, motion="rolling-shutter"),
        "smooth": solve_recording(uv, cov, world, mask, **common, smooth=True),
    }
    return sim.trajectory.position_m[sl], mask.sum(1), sols


def _z(truth, sol, frames):
    return (sol.position_m[frames] - truth[frames]) / sol.sigma_position_m[frames]


def test_smoothing_determines_the_three_led_frames(walk):
    truth, n_led, sols = walk
    three = n_led == 3
    assert three.sum() >= 10
    for name, sol in sols.items():
        ok = sol.status == Status.ok
        err = np.linalg.norm(sol.position_m - truth, axis=1)
        print(name, "3-LED frames ok", (ok & three).sum(), "median err mm", np.median(err[ok & three]) * 1e3,
              "coverage", np.mean(np.abs(_z(truth, sol, ok)) < 1.96, 0))  # fmt: skip
    sol = sols["smooth"]
    ok = sol.status == Status.ok
    assert np.all(ok[n_led >= 2]), sol.status  # every frame with 2 or more LEDs takes part
    err = np.linalg.norm(sol.position_m - truth, axis=1)
    assert np.median(err[three]) < 0.015, err[three]
    z = _z(truth, sol, ok)
    assert np.mean(np.abs(z) < 1.96) > 0.85 and np.max(np.abs(z)) < 5, z
    assert sol.process_noise is not None and np.all(sol.process_noise > 0)
    assert 0.7 < sol.pixel_factor < 1.4


def test_unsmoothed_three_led_frames_are_confidently_wrong(walk):
    """What the smoothing is for: without it the same 3-LED frames come out `ok` far outside their
    intervals (the lattice's collinear triples, the rolling-shutter interpolation's alternating
    mode). If this starts to fail, the unsmoothed model was fixed: revisit the docs' comparison."""
    truth, n_led, sols = walk
    sol = sols["rolling_shutter"]
    bad = (sol.status == Status.ok) & (n_led == 3)
    z = np.abs(_z(truth, sol, bad))
    assert bad.any() and np.mean(z < 1.96) < 0.5, z


def test_process_noise_is_estimated_per_axis(walk):
    """The simulator's walk keeps the camera at one height (its z velocity never changes) while it
    walks at 1 m/s in x and y: the vertical velocity-change level comes out at the prior's floor,
    far below the horizontal ones (one pooled level gave the bridged frames 2-3x too small sigma)."""
    from occjax.geometry.smooth_prior import GROUPS

    truth, n_led, sols = walk
    q = dict(zip(GROUPS, sols["smooth"].process_noise, strict=True))
    assert len(q) == 12
    assert q["process_position_q2_z"] < 0.1 * min(q["process_position_q2_x"], q["process_position_q2_y"]), q

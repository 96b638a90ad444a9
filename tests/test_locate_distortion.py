"""``locate``'s joint solver on a phone-like lens with the focal length estimated (issue 13
acceptance): Monte Carlo RMSE within 10 % of the Cramer-Rao bound with the lens modelled.

Scene: :mod:`occjax.testing.lens_scene` (4000 x 3000 px, f = 3000 px, OpenCV k1 = -0.1: the corner
moves ~170 px; LEDs imaged out to 90 % of the half-diagonal; pixels by ``cv2.projectPoints``,
independent of the package's ``project``); 1 px centre noise, IMU roll/pitch 0.5 deg. The >= 1000-trial
study over five scenarios: scripts/geometry_distortion.py (docs/geometry.md)."""

import functools

import numpy as np
import pytest
from scipy.stats import chi2 as chi2_dist

from occjax import geometry as geo
from occjax.geometry import crlb
from occjax.locate import CameraSetup, solve_frames
from occjax.testing.lens_scene import CX, CY, LENS, F, lens_scene

SIGMA, IMU_SIGMA = 1.0, np.deg2rad(0.5)
TRIALS = 1024
N_SLOTS = 9  # every scenario padded to 9 LED slots (mask): one compiled shape


@functools.cache
def monte_carlo(n, tilt, lens):
    """TRIALS noise draws of one pose solved by locate.solve_frames (focal free, ``lens`` known)."""
    sc = lens_scene(n, tilt, seed=43)
    leds, uv, C, rv, rp = sc["leds"], sc["uv"], sc["C"], sc["rvec"], sc["rp"]
    rng = np.random.default_rng(1)
    pad = lambda x: np.concatenate([x, np.zeros((N_SLOTS - n,) + x.shape[1:])])
    uvn = pad(uv)[None] + rng.normal(0, SIGMA, (TRIALS, N_SLOTS, 2))
    rpn = np.asarray(rp)[None] + rng.normal(0, IMU_SIGMA, (TRIALS, 2))
    world = np.broadcast_to(pad(leds), (TRIALS, N_SLOTS, 3))
    mask = np.broadcast_to(np.arange(N_SLOTS) < n, (TRIALS, N_SLOTS))
    setup = CameraSetup(None, CX, CY, "test", distortion=lens)
    sol = solve_frames(uvn, world, mask, setup, rpn, np.full(TRIALS, IMU_SIGMA), pixel_sigma=SIGMA)
    fim = crlb.fisher_information(
        C, rv, F, leds, cx=CX, cy=CY, distortion=geo.RadialTangential(*LENS), pixel_sigma=SIGMA, imu_sigma=IMU_SIGMA
    )
    sol["crlb_rmse"] = float(np.sqrt(np.trace(np.asarray(crlb.crlb(fim))[3:6, 3:6])))
    sol["rmse"] = float(np.sqrt(np.mean(np.sum((sol["position"] - C) ** 2, 1))))
    sol["n"] = n
    return sol


# (9 LEDs, 0.35 rad): well determined; (4 LEDs, 0.1 rad): the f-depth valley, where a start
# without the lens' focal scale used to converge to another minimum (RMSE 10x the bound)
SCENARIOS = [(9, 0.35), (4, 0.1)]


@pytest.mark.parametrize("n,tilt", SCENARIOS)
def test_rmse_within_10_percent_of_crlb_with_the_lens_modelled(n, tilt):
    sol = monte_carlo(n, tilt, LENS)
    assert np.all(sol["status"] == "ok")
    assert np.all(np.isfinite(sol["focal"])) and np.all(sol["sigma_focal"] > 0)  # estimated per frame
    # 1024 trials: the sampling error of the RMSE is ~2 %, so 10 % is a > 4 sigma margin
    assert abs(sol["rmse"] / sol["crlb_rmse"] - 1) < 0.10, (sol["rmse"], sol["crlb_rmse"])
    # the reported per-frame sigma is the bound's size too
    sig = np.sqrt(np.median(np.sum(sol["sigma"] ** 2, 1)))
    assert abs(sig / sol["crlb_rmse"] - 1) < 0.10


def pixel_chi2_p(sol, n_params=7, n_imu=2):
    """Chi-square p-value of each frame's LED residuals (sum = n rms^2 / sigma^2; dof 2n + 2 - 7)."""
    n = sol["n"]
    return chi2_dist.sf(n * sol["rms"] ** 2 / SIGMA**2, 2 * n + n_imu - n_params)


@pytest.mark.parametrize("n,tilt", SCENARIOS)
def test_residuals_pass_their_chi2_test_with_the_lens_modelled(n, tilt):
    p = pixel_chi2_p(monte_carlo(n, tilt, LENS))
    assert np.mean(p < 0.01) < 0.03  # a false-alarm rate of about 1 %


def test_pinhole_model_is_biased_and_refuted():
    """Ignoring the lens (what locate did with f estimated before issue 13) moves the fix by
    several bound widths, and every frame's residuals fail the chi-square test of the noise."""
    sol = monte_carlo(9, 0.35, (0.0,) * 5)
    assert sol["rmse"] > 3 * sol["crlb_rmse"]
    assert np.all(pixel_chi2_p(sol) < 1e-6)


def test_the_full_opencv_model_is_read_from_meta_and_calibration(tmp_path):
    """All five OpenCV coefficients reach the solver's camera: from the recording's camera block, or
    (replacing it) from a calibration file; a camera block with none of them is a pinhole."""
    from types import SimpleNamespace

    from occjax.calibrate.result import make_calibration, write_calibration
    from occjax.locate import resolve_intrinsics

    meta = dict(fx=900.0, k1=-0.1, k2=0.02, p1=1e-3, p2=-5e-4, k3=0.01)
    rec = SimpleNamespace(camera=meta, width=1080, height=1920)
    s = resolve_intrinsics(rec)
    assert s.distortion == (-0.1, 0.02, 1e-3, -5e-4, 0.01) and s.distortion_source == "recording camera block"
    np.testing.assert_array_equal(np.asarray(s.camera().distortion.coefficients), s.distortion)
    cal = write_calibration(tmp_path / "cal.json", make_calibration((1080, 1920), focal_px=905.0, k1=-0.08, p2=2e-4))
    s = resolve_intrinsics(rec, calibration=cal)
    assert s.focal_px == 905.0 and s.distortion == (-0.08, 0.0, 0.0, 2e-4, 0.0)
    assert isinstance(resolve_intrinsics(SimpleNamespace(camera=dict(fx=900.0), width=10, height=10)).lens, geo.NoDistortion)
    assert geo.distortion_coefficients({"fx": 1.0}) is None
    assert geo.distortion_coefficients({"k1": None, "p2": "0.5"}) == (0.0, 0.0, 0.0, 0.5, 0.0)

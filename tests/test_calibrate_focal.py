"""LED bundle calibration of f (and cx, cy): accuracy vs truth, honesty of sigma, robustness,
refusal of degenerate capture sets, and the CRLB against the issue's table."""

import math

import numpy as np
import pytest

import occjax  # noqa: F401
from occjax.calibrate.errors import CalibrationError
from occjax.calibrate.focal import arrays_from_points, calibrate_focal
from occjax.calibrate.identifiability import crlb, expected_rel_sigma_f, plan, random_capture_set
from occjax.geometry import so3_exp, so3_log

F_TRUE = 650.0


def noisy(cs, rng, sigma=0.3):
    return cs["uv"] + rng.normal(0, sigma, cs["uv"].shape)


@pytest.mark.parametrize("seed,fit_pp", [(0, False), (1, True)])
def test_recovers_focal_within_3_sigma(seed, fit_pp):
    rng = np.random.default_rng(seed)
    cs = random_capture_set(rng, 20, 25, image_size=(800, 600), focal_px=F_TRUE)
    r = calibrate_focal(cs["world"], noisy(cs, rng), cs["mask"], 0.3, image_size=(800, 600), fit_principal_point=fit_pp)
    assert abs(r.focal_px - F_TRUE) < 3 * r.sigma_focal_px
    assert abs(r.focal_px - F_TRUE) / F_TRUE < 0.01
    assert 0.5 < r.sigma_focal_px < 6
    # reported sigma equals the CRLB at truth to within the linearisation (a few %)
    b = crlb(
        cs["world"][None].repeat(20, 0)[r.frames_used],
        cs["rvecs"][r.frames_used],
        cs["tvecs"][r.frames_used],
        cs["mask"][r.frames_used],
        F_TRUE,
        cs["cx"],
        cs["cy"],
        0.3,
        fit_pp,
    )
    assert r.sigma_focal_px == pytest.approx(b.sigma_focal_px, rel=0.15)
    if fit_pp:
        assert abs(r.cx - cs["cx"]) < 3 * r.sigma_cx and abs(r.cy - cs["cy"]) < 3 * r.sigma_cy
    # poses recovered
    u = r.frames_used
    dR = np.einsum("fij,fkj->fik", np.asarray(so3_exp(r.rvecs[u])), np.asarray(so3_exp(cs["rvecs"][u])))
    assert np.degrees(np.max(np.linalg.norm(np.asarray(so3_log(dR)), axis=1))) < 2.0


def test_noise_free_is_exact():
    rng = np.random.default_rng(3)
    cs = random_capture_set(rng, 12, 20, focal_px=F_TRUE)
    r = calibrate_focal(cs["world"], cs["uv"], cs["mask"], 0.3, cx=0.0, cy=0.0)
    assert r.focal_px == pytest.approx(F_TRUE, abs=1e-6)
    assert r.chi2 < 1e-12


def test_coverage_small_study():
    """Small version of scripts/calibrate_focal_study.py: 40 trials at +-25 deg."""
    rng = np.random.default_rng(11)
    z = []
    for _ in range(40):
        cs = random_capture_set(rng, 20, 25, focal_px=F_TRUE)
        r = calibrate_focal(cs["world"], noisy(cs, rng), cs["mask"], 0.3, cx=0.0, cy=0.0)
        z.append((r.focal_px - F_TRUE) / r.sigma_focal_px)
        assert abs(r.focal_px - F_TRUE) / F_TRUE < 0.006
    z = np.abs(np.array(z))
    assert np.mean(z <= 3) >= 0.95
    assert 0.5 <= np.mean(z <= 1) <= 0.86  # binomial(40, 0.68) 99.8% range


@pytest.mark.parametrize("loss", ["huber", "cauchy"])
def test_wrong_decodes_are_found_and_excluded(loss):
    rng = np.random.default_rng(5)
    cs = random_capture_set(rng, 30, 25, image_size=(800, 600), focal_px=F_TRUE)
    uv = noisy(cs, rng)
    m = cs["mask"]
    frames = [f for f in range(30) if m[f].sum() >= 7][:4]
    for f in frames:  # a wrong decode: the IDs of the frame's LEDs rotated by one
        j = np.nonzero(m[f])[0]
        uv[f, j] = uv[f, np.roll(j, 1)]
    r = calibrate_focal(cs["world"], uv, m, 0.3, image_size=(800, 600), loss=loss)
    assert sorted(r.outlier_frames) == frames
    assert not set(frames) & set(r.frames_used)
    assert abs(r.focal_px - F_TRUE) < 3 * r.sigma_focal_px
    # plain least squares is ruined by the same data
    lin = calibrate_focal(cs["world"], uv, m, 0.3, image_size=(800, 600), loss="linear", check=False)
    assert lin.chi2_scale > 5


def test_single_swapped_pair_flags_points_not_frame():
    rng = np.random.default_rng(6)
    cs = random_capture_set(rng, 20, 25, focal_px=F_TRUE)
    uv = noisy(cs, rng)
    uv[4, [0, 8]] = uv[4, [8, 0]]
    r = calibrate_focal(cs["world"], uv, cs["mask"], 0.3, cx=0.0, cy=0.0)
    # either the two points or the whole frame is flagged, and nothing else
    assert {(4, 0), (4, 8)} <= set(r.outlier_points) or r.outlier_frames == [4]
    assert all(p[0] == 4 for p in r.outlier_points)
    assert abs(r.focal_px - F_TRUE) < 3 * r.sigma_focal_px


@pytest.mark.parametrize("dist", [(2.2, 2.2), (2.0, 2.5)])
def test_fronto_parallel_set_is_refused(dist):
    rng = np.random.default_rng(7)
    cs = random_capture_set(rng, 20, 0.0, dist_m=dist, focal_px=F_TRUE)
    with pytest.raises(CalibrationError, match="not determined.*tilt"):
        calibrate_focal(cs["world"], noisy(cs, rng), cs["mask"], 0.3, cx=0.0, cy=0.0, f_init=600.0)


def test_too_few_leds_refused():
    rng = np.random.default_rng(8)
    cs = random_capture_set(rng, 5, 20)
    m = cs["mask"].copy()
    m[:, 3:] = False
    with pytest.raises(CalibrationError, match=">= 4 identified LEDs"):
        calibrate_focal(cs["world"], cs["uv"], m, 0.3, cx=0.0, cy=0.0)


@pytest.mark.parametrize("tilt,lo,hi", [(6, 0.02, 0.06), (14, 0.0035, 0.011), (26, 0.0010, 0.0035)])
def test_crlb_matches_issue_table_order(tilt, lo, hi):
    """Issue: 4 % at +-6 deg, 0.7 % at +-14, 0.26 % at +-26 (20 poses, 3x3 LEDs 0.5 m, 2-2.5 m,
    f 650, 0.3 px). Our random designs give 3.3 / 0.59 / 0.16 % (roll, pitch uniform) and
    5.8 / 1.05 / 0.29 % (random tilt axis): the same order, see docs/calibration.md."""
    rel = expected_rel_sigma_f(tilt, n_designs=6)
    assert lo < rel < hi


def test_crlb_scales_with_noise_and_poses():
    rng = np.random.default_rng(9)
    cs = random_capture_set(rng, 20, 20)
    a = crlb(cs["world"], cs["rvecs"], cs["tvecs"], cs["mask"], 650.0, 0, 0, 0.3)
    b = crlb(cs["world"], cs["rvecs"], cs["tvecs"], cs["mask"], 650.0, 0, 0, 0.6)
    assert b.sigma_focal_px == pytest.approx(2 * a.sigma_focal_px, rel=1e-9)
    two = {k: np.concatenate([cs[k], cs[k]]) for k in ("rvecs", "tvecs", "mask")}
    c = crlb(cs["world"], two["rvecs"], two["tvecs"], two["mask"], 650.0, 0, 0, 0.3)
    assert c.sigma_focal_px == pytest.approx(a.sigma_focal_px / math.sqrt(2), rel=1e-6)
    assert a.max_abs_corr_f_depth > 0.5


def test_crlb_matches_finite_difference_fisher():
    """Independent check: dense Fisher information from finite-difference Jacobians of
    cv2.projectPoints over all parameters (numpy), inverted densely."""
    import cv2

    rng = np.random.default_rng(10)
    cs = random_capture_set(rng, 4, 20)
    F = 4
    x0 = np.concatenate([np.concatenate([cs["rvecs"], cs["tvecs"]], 1).ravel(), [650.0]])

    def model(x):
        p = x[:-1].reshape(F, 6)
        K = np.array([[x[-1], 0, 0], [0, x[-1], 0], [0, 0, 1.0]])
        out = [cv2.projectPoints(cs["world"], p[i, :3], p[i, 3:], K, None)[0][:, 0][cs["mask"][i]] for i in range(F)]
        return np.concatenate(out).ravel()

    J = np.zeros((model(x0).size, x0.size))
    for k in range(x0.size):
        h = 1e-6 * max(1.0, abs(x0[k]))
        e = np.zeros_like(x0)
        e[k] = h
        J[:, k] = (model(x0 + e) - model(x0 - e)) / (2 * h)
    cov = np.linalg.inv(J.T @ J / 0.3**2)
    b = crlb(cs["world"], cs["rvecs"], cs["tvecs"], cs["mask"], 650.0, 0, 0, 0.3)
    assert b.sigma_focal_px == pytest.approx(math.sqrt(cov[-1, -1]), rel=1e-4)


def test_plan_recommends_enough_tilt():
    p = plan(0.005, tilts=(6, 14, 26), n_poses=(20, 80), n_side=(3,))
    rec = p["recommendation"]
    assert rec is not None and rec["rel_sigma_f"] <= 0.005
    assert rec["tilt_deg"] >= 14
    assert all(r["rel_sigma_f"] > 0.005 for r in p["table"] if r["tilt_deg"] == 6 and r["n_poses"] == 20)


def test_arrays_from_points():
    leds = {3: [0, 0, 3], 1: [1, 0, 3], 7: [0, 1, 3]}
    pts = [[(1, 10, 20), (3, 11, 21), (99, 0, 0)], [(7, 5, 6, 0.5), (7, 6, 6)]]
    world, uv, mask, sigma, ids = arrays_from_points(pts, leds)
    assert list(ids) == [1, 3, 7]
    assert mask.tolist() == [[True, True, False], [False, False, False]]
    assert uv[0, 1].tolist() == [11, 21]
    assert world[2].tolist() == [0, 1, 3]


def test_imu_prior_tightens_and_is_consistent():
    """A gravity (roll/pitch) prior breaks part of the f-depth degeneracy; with the true attitude
    and a tight sigma the estimate stays unbiased (checks the prior's convention)."""
    from occjax.calibrate import estimate_shared_focal
    from occjax.calibrate.identifiability import attitude_of

    rng = np.random.default_rng(12)
    cs = random_capture_set(rng, 20, 8, focal_px=F_TRUE)
    uv = noisy(cs, rng)
    roll, pitch, _ = attitude_of(cs["rvecs"])
    s = np.radians(0.1)
    rp = np.stack([roll, pitch], 1) + s * rng.normal(size=(20, 2))
    plain = calibrate_focal(cs["world"], uv, cs["mask"], 0.3, cx=0.0, cy=0.0, check=False)
    pri = calibrate_focal(cs["world"], uv, cs["mask"], 0.3, cx=0.0, cy=0.0, imu_rp=rp, imu_sigma_rad=s)
    assert pri.sigma_focal_px < 0.5 * plain.sigma_focal_px
    assert abs(pri.focal_px - F_TRUE) < 3 * pri.sigma_focal_px
    b = crlb(cs["world"], cs["rvecs"], cs["tvecs"], cs["mask"], F_TRUE, 0, 0, 0.3, imu_sigma_rad=s)
    assert pri.sigma_focal_px == pytest.approx(b.sigma_focal_px, rel=0.2)  # at the estimate vs truth
    world = np.broadcast_to(cs["world"], (20, 9, 3))
    f, sf = estimate_shared_focal(
        uv, world, cs["mask"], cx=0.0, cy=0.0, imu_rp=rp, imu_sigma=np.full(20, s), pixel_sigma=0.3
    )
    assert f == pytest.approx(pri.focal_px, rel=1e-6) and sf == pytest.approx(pri.sigma_focal_px, rel=1e-6)


def test_outline_centres_of_tilted_discs_need_the_outline_model():
    """The decoder measures the centre of each disc's image outline, which on a tilted view is not
    the image of the LED centre (perspective offset). Noise-free outline centres from the closed
    form (the pole of the line at infinity of the projected circle's conic, not the bundle's own
    formula): with ``radius_m`` the focal length is exact, without it biased."""
    rng = np.random.default_rng(3)
    cs = random_capture_set(rng, 12, 25, focal_px=F_TRUE)
    r_m = 0.085
    K = np.array([[F_TRUE, 0.0, 0.0], [0.0, F_TRUE, 0.0], [0.0, 0.0, 1.0]])
    uv = np.zeros(cs["uv"].shape)
    for i in range(len(cs["rvecs"])):
        R = np.asarray(so3_exp(cs["rvecs"][i]))
        for j, X in enumerate(cs["world"]):
            H = K @ np.stack([R[:, 0], R[:, 1], R @ X + cs["tvecs"][i]], 1)  # plane axes: world x, y
            Hi = np.linalg.inv(H)
            c = np.linalg.solve(Hi.T @ np.diag([1.0, 1.0, -r_m * r_m]) @ Hi, [0.0, 0.0, 1.0])
            uv[i, j] = c[:2] / c[2]
    off = np.hypot(*(uv - cs["uv"])[cs["mask"]].T)
    assert off.max() > 0.1  # the offset is real at these tilts
    r = calibrate_focal(cs["world"], uv, cs["mask"], 0.3, cx=0.0, cy=0.0, radius_m=r_m)
    assert r.focal_px == pytest.approx(F_TRUE, abs=1e-4)
    plain = calibrate_focal(cs["world"], uv, cs["mask"], 0.3, cx=0.0, cy=0.0)
    assert abs(plain.focal_px - F_TRUE) > 100 * abs(r.focal_px - F_TRUE)

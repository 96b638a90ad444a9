"""Lens distortion estimated by the LED-bundle calibration (issue 13 acceptance): a phone-like
portrait frame (756 x 1008 px, f = 725 px) with OpenCV k1 = -0.1 (the image corner, r = 0.87 in
normalised units, moves 7.6 % inwards). The captures are made by ``cv2.projectPoints`` (not the
package's own ``project``), so the test is independent of the model under test."""

import cv2
import numpy as np
import pytest
from scipy.stats import chi2 as chi2_dist

from occjax.calibrate.focal import calibrate_focal
from occjax.calibrate.identifiability import led_grid, random_capture_set

W, H, F, K1, SIGMA = 756, 1008, 725.0, -0.1, 0.3
CX, CY = (W - 1) / 2, (H - 1) / 2


def capture(seed, n_poses=30, tilt_deg=25.0):
    """Poses of random_capture_set, pixels by OpenCV through the distorting lens, 0.3 px noise."""
    rng = np.random.default_rng(seed)
    cs = random_capture_set(rng, n_poses, tilt_deg, led_grid(3, 0.5, 3.0), image_size=(W, H), focal_px=F)
    K = np.array([[F, 0, CX], [0, F, CY], [0, 0, 1.0]])
    dist = np.array([K1, 0.0, 0.0, 0.0, 0.0])
    uv = np.stack(
        [cv2.projectPoints(cs["world"], r, t, K, dist)[0][:, 0] for r, t in zip(cs["rvecs"], cs["tvecs"], strict=True)]
    )
    inside = (uv[..., 0] >= 0) & (uv[..., 0] <= W - 1) & (uv[..., 1] >= 0) & (uv[..., 1] <= H - 1)
    mask = cs["mask"] & inside
    return cs["world"], uv + rng.normal(0, SIGMA, uv.shape), mask


@pytest.fixture(scope="module")
def fits():
    out = []
    for seed in range(6):
        world, uv, mask = capture(seed)
        dist = calibrate_focal(world, uv, mask, SIGMA, image_size=(W, H), fit_distortion=("k1",))
        pin = calibrate_focal(world, uv, mask, SIGMA, image_size=(W, H), check=False)
        out.append((dist, pin))
    return out


def test_k1_recovered_within_2_sigma(fits):
    """Each set: k1 within 2 sigma (with 6 sets a 95 % interval misses all 6 with p < 1e-7, and at
    most 1 miss is allowed); f within 3 sigma."""
    z_k1 = np.array([(d.distortion[0] - K1) / d.sigma_distortion[0] for d, _ in fits])
    z_f = np.array([(d.focal_px - F) / d.sigma_focal_px for d, _ in fits])
    assert np.sum(np.abs(z_k1) > 2) <= 1, z_k1
    assert np.all(np.abs(z_f) < 3), z_f
    for d, _ in fits:
        assert d.fit_distortion == ("k1",)
        assert d.distortion[1:] == (0.0,) * 4 and d.sigma_distortion[1:] == (0.0,) * 4  # not fitted
        assert 0 < d.sigma_distortion[0] < 0.02  # informative, not a prior echo
        # the reported sigma is the CRLB of the corner's distortion (px) the CLI's advice uses
        assert np.isfinite(d.bound.sigma_corner_px) and d.bound.sigma_corner_px > 0


def test_pinhole_model_is_refuted_by_its_own_chi2(fits):
    """Without the distortion model the same captures fail the chi-square test of their own noise
    (even after the robust loss has dropped the worst-fitting points as outliers) and f is biased;
    with it they pass."""
    for d, p in fits:
        assert chi2_dist.sf(p.chi2, p.dof) < 1e-6, (p.chi2, p.dof)
        assert chi2_dist.sf(d.chi2, d.dof) > 1e-3, (d.chi2, d.dof)
        assert abs(p.focal_px - F) > 3 * d.sigma_focal_px

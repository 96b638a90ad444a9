"""The recording's pixel variance factor sigma_0 (Foerstner's variance component of the LED
centres, occjax.geometry.recording): the reported covariance carries its estimate where the
centres scatter more than their covariances, and where they scatter significantly less (the
decoder's covariance too large, by more than 2 standard errors of the estimate); a factor below 1
within its own noise is not applied (``applied_pixel_variance``)."""

import numpy as np
import pytest

from occjax.geometry.recording import PRIOR_DOF, SHRINK_SIGMAS, applied_pixel_variance, solve_recording
from occjax.testing.sim_truth import still_camera_with_outliers

SIGMA = 0.05  # px, the centres' true noise


def test_a_factor_below_one_is_applied_only_beyond_its_own_noise():
    for rho in (20.0, 200.0, 2000.0):
        se0 = 1 / np.sqrt(2 * (rho + PRIOR_DOF))  # the standard error at sigma_0 = 1
        assert applied_pixel_variance(1.3**2, rho) == pytest.approx(1.3**2)  # above 1: always
        assert applied_pixel_variance(1.01**2, rho) == pytest.approx(1.01**2)
        inside = 1.0 - 0.9 * SHRINK_SIGMAS * se0  # within 2 se of 1: not applied
        assert applied_pixel_variance(inside**2, rho) == 1.0
        s = 1.0 - 1.5 * SHRINK_SIGMAS * se0  # clearly below: applied
        assert applied_pixel_variance(s**2, rho) == pytest.approx(s**2)


@pytest.fixture(scope="module")
def still():
    """paper-table3 (40 frames of 4 LEDs): the simulator's outline centres + 0.05 px, solved with
    that covariance and with covariances (2 sigma)^2 (the decoder's covariance 2x too large); one
    LED of every other frame 2.5 px off (a real misfit)."""
    sim, obs, _, uv_bad, bad, common = still_camera_with_outliers(SIGMA)
    mask, n = obs["mask"], len(bad)
    eye = np.broadcast_to(np.eye(2), mask.shape + (2, 2))
    right = solve_recording(uv_bad, SIGMA**2 * eye, obs["world"], mask, **common)
    large = solve_recording(uv_bad, (2 * SIGMA) ** 2 * eye, obs["world"], mask, **common)
    return bad, right, large, sim.trajectory.position_m[:n]


def test_a_covariance_twice_too_large_is_shrunk_and_the_misfit_still_rejected(still):
    bad, right, large, truth = still
    # the right covariance: a factor near 1, applied as estimated or not at all
    assert abs(right.pixel_factor - 1.0) < 3 * right.pixel_factor_se
    assert right.pixel_factor_applied in (1.0, pytest.approx(right.pixel_factor))
    # twice too large: the estimate is ~0.5 (its weak prior at 1 pulls it up a little), well beyond
    # its noise, and applied: the sigma is near the one of the right covariance (2x without it)
    assert large.pixel_factor == pytest.approx(0.5 * right.pixel_factor, rel=0.1)
    assert large.pixel_factor < 1.0 - 5 * large.pixel_factor_se
    assert large.pixel_factor_applied == pytest.approx(large.pixel_factor)
    ok = (right.status == 0) & (large.status == 0)
    assert ok.sum() >= 35
    ratio = large.sigma_position_m[ok] / right.sigma_position_m[ok]
    want = 2 * large.pixel_factor_applied / right.pixel_factor_applied
    np.testing.assert_allclose(ratio, want, rtol=0.05)
    assert np.all(ratio < 1.15)
    # the misfits are rejected either way (the rejection's scale is the robust one, not sigma_0)
    assert np.array_equal(large.rejected_leds, bad) and np.array_equal(right.rejected_leds, bad)
    z = (large.position_m[ok] - truth[ok]) / large.sigma_position_m[ok]
    assert np.mean(np.abs(z) < 1.96) > 0.85, np.mean(np.abs(z) < 1.96, 0)

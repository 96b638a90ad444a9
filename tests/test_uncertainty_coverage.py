"""Calibration: nominal 68 % / 95 % intervals cover the truth at their rates (binomial test)."""

import jax
import numpy as np
import pytest
from scipy import stats

from occjax.uncertainty.coverage import LEVELS, binomial_ok, emcee_coverage, laplace_coverage, summarise
from occjax.uncertainty.synthetic import grid_leds, make_truth

TRUTH = make_truth([0.15, 0.1, 0.5], 0.05, -0.03, 0.4, 600.0)
NOISE = dict(sigma_px=1.5, sigma_gyro_rad=np.deg2rad(1.0), sigma_f_px=30.0)


def test_binomial_ok_rejects_miscalibration():
    assert binomial_ok(68, 100, 0.6827)
    assert not binomial_ok(40, 100, 0.6827)
    assert not binomial_ok(100, 100, 0.6827)


def test_laplace_coverage_is_nominal():
    n = 300
    r = laplace_coverage(jax.random.PRNGKey(11), TRUTH, grid_leds(4, 0.6, 2.5), n, **NOISE)
    assert r["ok"].all()
    for q, (c68, c95) in summarise(r["hits"]).items():
        assert binomial_ok(round(c68 * n), n, LEVELS[0]), (q, c68)
        assert binomial_ok(round(c95 * n), n, LEVELS[1]), (q, c95)
    # z-scores are standard normal (KS), the sharper check of the same calibration
    for j in range(4):
        assert stats.kstest(r["z"][:, j], "norm").pvalue > 1e-3


def test_laplace_coverage_detects_overconfidence():
    """The test can fail: a model that claims 3x smaller pixel noise than the truth under-covers."""
    n = 300  # same shapes as above: shares the compilation
    leds = grid_leds(4, 0.6, 2.5)
    # frames made with 3x the pixel noise the model is told about
    import equinox as eqx

    from occjax.uncertainty.anchors import all_pairs
    from occjax.uncertainty.coverage import _frames, map_laplace_batch

    fr = _frames(jax.random.PRNGKey(5), TRUTH, leds, n, **{**NOISE, "sigma_px": 4.5})
    fr = eqx.tree_at(lambda d: d.sigma_px, fr, fr.sigma_px / 3.0)
    _, ok, mean, std, _ = map_laplace_batch(fr, jax.numpy.asarray(all_pairs(4)))
    z = (np.asarray(mean[:, 0]) - float(TRUTH.C[0])) / np.asarray(std[:, 0])
    cover = np.mean(np.abs(z) <= 1.0)
    assert not binomial_ok(round(cover * n), n, LEVELS[0])


@pytest.mark.parametrize("seed", [0])
def test_emcee_coverage_is_nominal(seed):
    n = 10
    r = emcee_coverage(jax.random.PRNGKey(seed), TRUTH, grid_leds(4, 0.6, 2.5), n, **NOISE)
    assert r["converged"].mean() >= 0.8
    # pool the 4 quantities (correlated, so this is a loose check)
    for j, p in enumerate(LEVELS):
        k = int(r["hits"][:, :, j].sum())
        assert binomial_ok(k, 4 * n, p), (p, k)

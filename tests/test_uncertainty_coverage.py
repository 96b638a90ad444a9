"""Calibration: nominal 68 % / 95 % intervals cover the truth at their rates (binomial test)."""

import jax
import numpy as np
import pytest
from scipy import stats

from occjax.uncertainty.coverage import LEVELS, binomial_ok, emcee_coverage, laplace_coverage, summarise
from occjax.uncertainty.mcmc import sample_posterior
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

    from occjax.geometry.ranging import all_pairs
    from occjax.uncertainty.coverage import _frames, map_laplace_batch

    fr = _frames(jax.random.PRNGKey(5), TRUTH, leds, n, **{**NOISE, "sigma_px": 4.5})
    fr = eqx.tree_at(lambda d: d.obs.cov_px, fr, fr.obs.cov_px / 9.0)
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


def _study_frames(n, key=1):
    """Frames of the docs/results.md calibration study (LEDs padded to 9, 2 px, 2 deg, 30 px)."""
    from occjax.study.paper import pad
    from occjax.uncertainty.coverage import _frames

    leds, mask = pad(grid_leds(4, 0.6, 2.5))
    noise = dict(sigma_px=2.0, sigma_gyro_rad=np.deg2rad(2.0), sigma_f_px=30.0, mask=mask)
    return _frames(jax.random.PRNGKey(key), TRUTH, jax.numpy.asarray(leds), n, **noise)


def test_emcee_matches_importance_reference():
    """The sampler against the chain-free reference posterior (importance sampling from the
    Laplace Gaussian) on the calibration-study frames whose emcee z/f 95 % intervals missed the
    truth (frames 6, 23, 42 of the study key) and one that did not (0): a sampler defect
    (under-dispersed chains, short burn-in, a wrong proposal ratio) shows here as a width ratio
    off 1 or shifted quantiles, far more sharply than a 10-frame coverage count can."""
    import warnings

    from occjax.uncertainty import ChainWarning, importance_posterior

    fr = _study_frames(43)
    P = [0.02275, 0.15865, 0.84135, 0.97725]
    ratios, shifts = [], []
    for t in (0, 6, 23, 42):
        d = jax.tree_util.tree_map(lambda a, t=t: a[t], fr)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ChainWarning)
            res = sample_posterior(d, seed=t, start="scan")
        ref = importance_posterior(d, res.map, res.laplace, seed=t)
        assert ref.ess > 2000, ref.ess
        x = np.column_stack([res.draws["position"], res.draws["focal"]])
        q_mc, q_is, sd = np.quantile(x, P, axis=0), ref.quantile(P), ref.std()
        shifts.append((q_mc - q_is) / sd)
        ratios.append((q_mc[3] - q_mc[0]) / (q_is[3] - q_is[0]))
    shifts, ratios = np.array(shifts), np.array(ratios)
    # per-frame noise of an endpoint is ~0.1 sd at 2.3 % / 97.7 % (1000-frame study): 4.5 sigma
    assert np.abs(shifts).max() < 0.45, shifts.round(3)
    # mean 95 % width ratio over 4 frames x 4 quantities (noise ~1 %)
    assert abs(ratios.mean() - 1) < 0.04, ratios.round(3)


@pytest.mark.slow
def test_emcee_coverage_400_frames():
    """Coverage of emcee intervals on 400 frames of the calibration study (~3 min on one core);
    the 100-frame z/f 95 % shortfall of 0.89 was sampling noise of those frames."""
    from occjax.study.paper import pad

    leds, mask = pad(grid_leds(4, 0.6, 2.5))
    noise = dict(sigma_px=2.0, sigma_gyro_rad=np.deg2rad(2.0), sigma_f_px=30.0, mask=mask)
    n = 400
    r = emcee_coverage(jax.random.PRNGKey(1), TRUTH, leds, n, **noise)
    assert r["converged"].mean() >= 0.95
    for q, (c68, c95) in summarise(r["hits"]).items():
        assert binomial_ok(round(c68 * n), n, LEVELS[0]), (q, c68)
        assert binomial_ok(round(c95 * n), n, LEVELS[1]), (q, c95)

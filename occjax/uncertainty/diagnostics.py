"""Where emcee and the Laplace Gaussian disagree: skewness, excess kurtosis and the
Kolmogorov-Smirnov distance of a sampled marginal against its Gaussian approximation."""

from __future__ import annotations

import numpy as np
from scipy import stats


def marginal_diagnostics(samples, mean, std) -> dict:
    """``samples (M,)`` of one scalar vs ``N(mean, std^2)``.

    Returns ``skew``, ``excess_kurtosis``, ``ks`` (sup |F_emp - F_gauss|), ``std_ratio``
    (sample std / std) and ``mean_shift_sigma`` ((sample mean - mean) / std).
    """
    x = np.asarray(samples, dtype=float)
    ks = stats.kstest(x, "norm", args=(float(mean), float(std))).statistic
    return {
        "skew": float(stats.skew(x)),
        "excess_kurtosis": float(stats.kurtosis(x)),
        "ks": float(ks),
        "std_ratio": float(x.std() / std),
        "mean_shift_sigma": float((x.mean() - mean) / std),
    }

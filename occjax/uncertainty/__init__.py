"""Uncertainty of single-frame pose/position estimates: emcee posterior, Laplace covariance,
Cramer-Rao bound, the paper's eq. (19) weights and coverage checks.

Public API::

    make_frame, Frame, log_prob, log_prob_batch, residuals     (model)
    map_estimate, map_from_solve, MapResult                         (MAP start)
    laplace, crlb, gaussian_at, Gaussian                            (linearised)
    sample_posterior, PosteriorResult, ChainWarning                 (emcee)
    foot_points, derived, derived_batch                             (anchors, eq. 12-15)
    marginal_diagnostics                                            (non-Gaussianity)
    importance_posterior, ImportanceResult                          (reference posterior)
"""

from occjax.uncertainty.anchors import derived, derived_batch, foot_points
from occjax.uncertainty.diagnostics import marginal_diagnostics
from occjax.uncertainty.importance import ImportanceResult, importance_posterior
from occjax.uncertainty.laplace import Gaussian, crlb, gaussian_at, laplace
from occjax.uncertainty.map import MapResult, map_estimate, map_from_solve
from occjax.uncertainty.mcmc import ChainWarning, PosteriorResult, sample_posterior
from occjax.uncertainty.model import Frame, log_prob, log_prob_batch, make_frame, residuals

__all__ = [
    "ChainWarning",
    "Frame",
    "Gaussian",
    "ImportanceResult",
    "MapResult",
    "PosteriorResult",
    "crlb",
    "derived",
    "derived_batch",
    "foot_points",
    "gaussian_at",
    "importance_posterior",
    "laplace",
    "log_prob",
    "log_prob_batch",
    "make_frame",
    "map_estimate",
    "map_from_solve",
    "marginal_diagnostics",
    "residuals",
    "sample_posterior",
]

"""Block-tridiagonal + arrow linear algebra of the recording model against dense numpy."""

import numpy as np
import pytest

from occjax.geometry import block_tridiagonal as bt


def _random_system(F, p, k, seed):
    rng = np.random.default_rng(seed)
    # a random SPD block-tridiagonal + arrow matrix: J^T J of a random sparse Jacobian
    n = F * p + k
    H = np.zeros((n, n))
    for i in range(F):
        cols = list(range(i * p, min((i + 2) * p, F * p))) + list(range(F * p, n))
        J = rng.normal(size=(2 * p + 3, len(cols)))
        H[np.ix_(cols, cols)] += J.T @ J
    H += 1e-3 * np.eye(n)
    D = np.stack([H[i * p : (i + 1) * p, i * p : (i + 1) * p] for i in range(F)])
    B = np.stack(
        [H[i * p : (i + 1) * p, (i + 1) * p : (i + 2) * p] if i < F - 1 else np.zeros((p, p)) for i in range(F)]
    )
    W = np.stack([H[i * p : (i + 1) * p, F * p :] for i in range(F)])
    V = H[F * p :, F * p :]
    return H, D, B, W, V, rng


@pytest.mark.parametrize("F", [1, 2, 7])
def test_arrow_solve_and_covariance_match_dense(F):
    p, k = 6, 3
    H, D, B, W, V, rng = _random_system(F, p, k, F)
    g = rng.normal(size=F * p + k)
    sol = bt.solve_arrow(D, B, W, V, g[: F * p].reshape(F, p), g[F * p :])
    ref = np.linalg.solve(H, g)
    np.testing.assert_allclose(np.asarray(sol.dx).ravel(), ref[: F * p], rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(np.asarray(sol.dtheta), ref[F * p :], rtol=1e-9, atol=1e-10)
    cov = bt.marginal_covariance(sol)
    Hi = np.linalg.inv(H)
    for i in range(F):
        s = slice(i * p, (i + 1) * p)
        np.testing.assert_allclose(np.asarray(cov.x[i]), Hi[s, s], rtol=1e-8, atol=1e-10)
        np.testing.assert_allclose(np.asarray(cov.x_theta[i]), Hi[s, F * p :], rtol=1e-8, atol=1e-10)
        if i < F - 1:
            n = slice((i + 1) * p, (i + 2) * p)
            np.testing.assert_allclose(np.asarray(cov.x_next[i]), Hi[s, n], rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(np.asarray(cov.theta), Hi[F * p :, F * p :], rtol=1e-8, atol=1e-10)

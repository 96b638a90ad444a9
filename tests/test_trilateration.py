"""Trilateration (eq. 16-19) against known positions, scipy, and degenerate geometries."""

import jax
import numpy as np
import pytest
from scipy.optimize import least_squares

from occjax import geometry as cam
from occjax.geometry import trilateration as tr
from occjax.geometry.paper_pipeline import paper_pipeline
from occjax.geometry.status import status_name

_lin = jax.jit(tr.trilaterate_linear)
_ref = jax.jit(tr.trilaterate_refine)
M_PAD = 8  # anchors padded to one shape per dimension (masked): few compilations


def _padded(fn):
    def call(L, r, m=None, w=None):
        n = len(L)
        m = np.ones(n, bool) if m is None else np.asarray(m, bool)
        Lp = np.zeros((M_PAD, L.shape[1]))
        Lp[:n] = L
        rp, mp, wp = np.zeros(M_PAD), np.zeros(M_PAD, bool), np.ones(M_PAD)
        rp[:n], mp[:n] = r, m
        if w is not None:
            wp[:n] = w
        return fn(Lp, rp, mp, wp)

    return call


lin, ref = _padded(_lin), _padded(_ref)


def anchors_ranges(seed, n, D, noise=0.0):
    rng = np.random.default_rng(seed)
    L = rng.uniform(-2, 2, (n, D))
    x = rng.uniform(-1, 1, D)
    r = np.linalg.norm(L - x, axis=1) + noise * rng.normal(size=n)
    return L, r, x


@pytest.mark.parametrize("D,n", [(2, 3), (2, 5), (3, 4), (3, 7)])
def test_exact_ranges_recover_position(D, n):
    L, r, x = anchors_ranges(n + D, n, D)
    for fn in (lin, ref):
        res = fn(L, r)
        assert int(res.status) == 0
        np.testing.assert_allclose(res.position, x, atol=1e-9)
        assert np.isfinite(float(res.cond))


@pytest.mark.parametrize("seed", range(3))
def test_weighted_refine_matches_scipy(seed):
    L, r, x = anchors_ranges(seed, 6, 2, noise=0.05)
    w = np.random.default_rng(seed + 100).uniform(0.5, 3.0, 6)
    res = ref(L, r, None, w)
    sp = least_squares(lambda p: w * (np.linalg.norm(L - p, axis=1) - r), x + 0.1, xtol=1e-14, ftol=1e-14)
    np.testing.assert_allclose(res.position, sp.x, atol=1e-8)


def test_eq19_weighting_equals_row_scaled_lstsq():
    """Eq. (19) rows scaled by w_i: compare with numpy lstsq built from eq. (17) by hand."""
    L, r, x = anchors_ranges(7, 5, 2, noise=0.02)
    sd, sxy = np.full(5, 0.05), np.abs(np.random.default_rng(1).normal(0.02, 0.01, (5, 2)))
    w = np.asarray(tr.eq19_weights(sd, sxy))
    np.testing.assert_allclose(w, 1 / np.sqrt(sd**2 + (sxy**2).sum(1)))
    A = np.array([[2 * (L[-1, 0] - L[i, 0]), 2 * (L[-1, 1] - L[i, 1])] for i in range(4)]) * w[:4, None]
    b = np.array([r[i] ** 2 - r[-1] ** 2 - L[i] @ L[i] + L[-1] @ L[-1] for i in range(4)]) * w[:4]
    np.testing.assert_allclose(lin(L, r, None, w).position, np.linalg.lstsq(A, b, rcond=None)[0], atol=1e-10)


def test_mask_equals_dropping_anchors():
    L, r, x = anchors_ranges(3, 6, 2, noise=0.03)
    m = np.array([1, 0, 1, 1, 0, 1], bool)
    Lg = L.copy()
    Lg[~m] = 1e6  # garbage in masked slots
    a = _ref(Lg, np.where(m, r, np.nan), m)
    b = ref(L[m], r[m])
    np.testing.assert_allclose(a.position, b.position, atol=1e-9)


@pytest.mark.parametrize(
    "case,D,expected",
    [
        ("collinear", 2, "degenerate_geometry"),
        ("coincident", 2, "degenerate_geometry"),
        ("too_few", 2, "too_few_anchors"),
        ("coplanar", 3, "degenerate_geometry"),
        ("too_few", 3, "too_few_anchors"),
    ],
)
def test_degenerate_geometry_status(case, D, expected):
    rng = np.random.default_rng(0)
    x = np.array([0.3, -0.2, 0.5])[:D]
    if case == "collinear":
        L = np.outer(np.linspace(-1, 1, 5), [1.0, 0.5])
    elif case == "coincident":
        L = np.tile(rng.normal(size=2), (4, 1))
    elif case == "coplanar":
        L = np.c_[rng.uniform(-1, 1, (6, 2)), np.full(6, 2.0)]
    else:
        L = rng.uniform(-1, 1, (D, D))
    r = np.linalg.norm(L - x, axis=1)
    for fn in (lin, ref):
        res = fn(L, r)
        assert status_name(res.status) == expected
    if case != "too_few":
        assert float(lin(L, r).cond) > tr.MAX_COND


N_PAD = 6  # pad every case to one shape (mask the rest): one compilation per weights mode


def padded(leds, uv):
    n = len(leds)
    m = np.arange(N_PAD) < n
    L = np.zeros((N_PAD, 3))
    P = np.full((N_PAD, 2), 1e4)  # garbage in masked slots
    L[:n], P[:n] = leds, uv
    return L, P, m


@pytest.mark.parametrize("n_leds", [3, 4, 6])
def test_paper_pipeline_level_camera_exact(n_leds):
    """Level camera (the paper's assumption): the pipeline recovers the camera exactly."""
    rng = np.random.default_rng(n_leds)
    leds = np.c_[rng.uniform(-1, 1, (n_leds, 2)), np.full(n_leds, 2.8)]
    C = np.array([0.3, -0.2, 1.1])
    rv, tv = cam.pose_from_attitude(C, 0.0, 0.0, 0.6)
    L, P, m = padded(leds, np.asarray(cam.project(leds, rv, tv, cam.pinhole(600.0, 400.0, 300.0))))
    for weights in (None, "propagated"):
        res = paper_pipeline(P, L, m, 600.0, 0.0, 0.0, 400.0, 300.0, weights=weights)
        assert int(res.status) == 0
        np.testing.assert_allclose(res.position_m, C, atol=1e-8)
        n_pairs = n_leds * (n_leds - 1) // 2
        assert np.sum(np.isfinite(res.ranges_m)) == n_pairs


def test_paper_pipeline_two_leds_too_few():
    leds = np.array([[0.0, 0.0, 2.8], [0.17, 0.0, 2.8]])
    rv, tv = cam.pose_from_attitude(np.array([0.1, 0.0, 1.0]), 0.0, 0.0)
    L, P, m = padded(leds, np.asarray(cam.project(leds, rv, tv, cam.pinhole(600.0, 400.0, 300.0))))
    res = paper_pipeline(P, L, m, 600.0, 0.0, 0.0, 400.0, 300.0)
    assert status_name(res.status) == "too_few_anchors"

"""One LED, one region: the joint assignment of a frame's regions to the LED map's IDs.

Each region k has a log-likelihood ``ll[k, i]`` for being the direct image of LED i (tones: its
measured frequency against LED i's tone; 2FSOOK: its track's symbol stream against LED i's
packets) and ``ll_none[k]`` for being none of them. Within one frame an LED is seen directly at
most once, so the labels are a matching: the maximum-likelihood one is a linear assignment
(Hungarian, ``scipy.optimize.linear_sum_assignment``) with one dummy column per region for
"unassigned".

A specular reflection of LED i carries LED i's modulation (the same tone, the same symbols), so
its likelihood under "LED i" equals the LED's own: the modulation cannot tell them apart. Their
radiance can: a passive reflection returns a fraction rho < 1 of the light (Fresnel, or a
metal's reflectance), and no optics raises the radiance of an image above the source's, so the
direct image is the brighter disc. With levels ``l`` (disc level above background, full scale
= 1) measured to a relative ``level_sigma``, region k being LED i's direct image while the other
regions consistent with i are its reflections has the log-probability
``b[k, i] = sum_j log Phi((l_k - l_j) / s_kj)``, ``s_kj = level_sigma * max(l_k, l_j)`` (two
saturated discs: ``Phi(0)``, a tie the frequencies then break with low confidence). The score of
k -> i is ``ll + b``. A region left unassigned that is consistent with an assigned LED and
fainter than its direct image is reported as its reflection.

Per region the result also holds the max-marginals: for every option (an ID it is consistent
with, or none) the best joint log-likelihood of the frame with the region forced to it, relative
to the frame's best. Their softmax is the region's confidence; they are the ``alternatives`` a
model check can exchange IDs among.
"""

from __future__ import annotations

import dataclasses

import numpy as np

_NEG = -1e12  # an impossible pairing (finite: linear_sum_assignment needs a feasible matrix)


@dataclasses.dataclass(frozen=True)
class Assignment:
    """label (K,): index into the IDs, -1 = unassigned; confidence (K,): posterior of the label;
    options: per region [(index or -1, log-likelihood relative to the frame's best)] best first;
    reflection_of (K,): index of the LED a region is a fainter copy of, -1 if none."""

    label: np.ndarray
    confidence: np.ndarray
    options: list
    reflection_of: np.ndarray


def radiance_term(cand: np.ndarray, level: np.ndarray, level_sigma: float = 0.05) -> np.ndarray:
    """(K, I) log-probability that region k is the brightest of the regions consistent with LED
    i (``cand`` (K, I) bool), i.e. that the others can be its reflections (module docstring)."""
    from scipy.special import log_ndtr  # (scipy imported on first use: decoder start-up)

    level = np.maximum(np.asarray(level, np.float64), 1e-6)
    K = len(level)
    lk, lj = level[:, None], level[None, :]
    pair = log_ndtr((lk - lj) / (level_sigma * np.maximum(lk, lj)))  # (K, K): k brighter than j
    pair[np.arange(K), np.arange(K)] = 0.0
    return pair @ cand.astype(np.float64)


def _solve(S, ll_none):
    """Best total and labels of the (K, I) score matrix with one dummy column per region."""
    from scipy.optimize import linear_sum_assignment

    K, n_ids = S.shape
    dummy = np.full((K, K), _NEG)
    np.fill_diagonal(dummy, ll_none)
    M = np.concatenate([S, dummy], axis=1)
    rows, cols = linear_sum_assignment(M, maximize=True)
    label = np.full(K, -1)
    label[rows] = np.where(cols < n_ids, cols, -1)
    return float(M[rows, cols].sum()), label


def assign(ll: np.ndarray, ll_none: np.ndarray, level: np.ndarray, *, level_sigma: float = 0.05) -> Assignment:
    """Joint maximum-likelihood labels of K regions over I IDs (module docstring).

    ll: (K, I) log-likelihood of region k being LED i (-inf: impossible); ll_none: (K,);
    level: (K,) disc levels. A pairing is considered only where ``ll > ll_none``.
    """
    ll = np.asarray(ll, np.float64).reshape(len(ll_none), -1)
    ll_none = np.asarray(ll_none, np.float64)
    K, n_ids = ll.shape
    if K == 0:
        return Assignment(np.zeros(0, np.int64), np.zeros(0), [], np.zeros(0, np.int64))
    cand = np.isfinite(ll) & (ll > ll_none[:, None])
    b = radiance_term(cand, level, level_sigma)
    S = np.where(cand, np.where(np.isfinite(ll), ll, 0.0) + b, _NEG)
    best, label = _solve(S, ll_none)
    conf = np.ones(K)
    options = []
    for k in range(K):
        opts = [int(i) for i in np.flatnonzero(cand[k])] + [-1]
        if len(opts) == 1:
            options.append([(-1, 0.0)])
            continue
        scores = []
        for j in opts:
            F = S.copy()
            F[k] = _NEG
            if j >= 0:
                F[k, j] = S[k, j]
            none_k = np.where(np.arange(K) == k, ll_none if j < 0 else _NEG, ll_none)
            scores.append(_solve(F, none_k)[0] - best)
        scores = np.asarray(scores)
        order = np.argsort(-scores, kind="stable")
        options.append([(opts[o], float(scores[o])) for o in order])
        lab = label[k]
        conf[k] = 1.0 / np.exp(scores - scores[opts.index(int(lab))]).sum()
    refl = np.full(K, -1)
    owner = {int(label[k]): k for k in range(K) if label[k] >= 0}
    for k in np.flatnonzero(label < 0):
        fits = [i for i in np.flatnonzero(cand[k]) if i in owner and level[owner[i]] >= level[k]]
        if fits:
            refl[k] = int(max(fits, key=lambda i: ll[k, i]))
    return Assignment(label.astype(np.int64), conf, options, refl.astype(np.int64))

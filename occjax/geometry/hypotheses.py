"""Why does a fix fail its model check? Hypotheses about the frame's data, scored by likelihood.

A frame whose fix fails :func:`occjax.geometry.check.check_fix` is re-solved under hypotheses
that each explain part of its data as a fault:

- ``drop``: one LED (or two, when enough remain to test the rest) is not what its ID says (a
  moved or wrong map entry, a reflection or a wrong ID): it is left out;
- ``exchange``: two LEDs of the frame have each other's IDs (swapped map entries, swapped IDs);
- ``alternative``: one LED has another ID the decoder considered (``alternatives``), one not
  otherwise in the frame (these two only where the LEDs alone leave a degree of freedom: on a
  minimal set any assignment fits exactly and only a prior, perhaps the faulty one, would test it);
- ``no_imu``: the IMU's roll/pitch are wrong (wrong units, a misaligned sensor): left out;
- ``free_focal``: a fixed focal length is wrong: estimated instead (joint solver only; it needs
  perspective, i.e. tilt, to be seen at all);
- ``consensus``: three or more LEDs are wrong: the LEDs of a minimal-set seed's consensus set
  (:mod:`occjax.geometry.minimal`, P3P or 4-point homography, MLESAC) are kept, the rest left out.

Each hypothesis is scored by its log-likelihood with an explicit outlier model (as in MLESAC): a
used LED contributes the Gaussian log-density of its residual under its centre covariance, an LED
the hypothesis leaves out that of an outlier uniform over the image (``-log(width height)``),
a used IMU the Gaussian log-density of its roll/pitch residual, a dropped one that of a uniform
attitude (``-log(2 pi^2)``, roll in (-pi, pi], pitch in (-pi/2, pi/2]), a freed focal length
that of a focal log-uniform over a factor 100 (``-log(f ln 100)``); an alternative ID adds the
decoder's log-likelihood of that ID relative to its first choice. The best hypothesis that passes
the check is kept; when none does, the best one's numbers are reported with the frame flagged.

All hypotheses of all frames are built as arrays (numpy broadcasting, no loop over hypotheses)
and solved and checked as one batch by the caller's solver.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

BASE, DROP, DROP2, EXCHANGE, ALTERNATIVE, NO_IMU, FREE_FOCAL, CONSENSUS = range(8)
KINDS = ("base", "drop", "drop2", "exchange", "alternative", "no_imu", "free_focal", "consensus")
MIN_CONSENSUS_OUTLIERS = 3
"""Consensus sets are hypotheses only where they leave out at least this many LEDs (one or two
are tried exhaustively by ``drop`` / ``drop2``)."""
LOG_UNIFORM_ATTITUDE = -math.log(2 * math.pi**2)  # density of (roll, pitch) uniform over its range
FOCAL_RANGE = 100.0  # a freed focal length: log-uniform over this factor


def log_uniform_focal(f):
    """Log-density (1/px) of a focal length log-uniform over a factor FOCAL_RANGE, at f px."""
    return -np.log(np.asarray(f, float) * math.log(FOCAL_RANGE))


def min_leds(estimate_focal: bool, has_imu: bool) -> int:
    """Fewest LEDs that leave at least one degree of freedom for the check (2 n + priors > params)."""
    k = 6 + int(estimate_focal) - 2 * int(has_imu)
    return k // 2 + 1


@dataclasses.dataclass
class Hypotheses:
    """H hypotheses over F frames of N LED slots (numpy arrays)."""

    frame: np.ndarray  # (H,) int: which frame
    mask: np.ndarray  # (H, N) bool: LEDs used
    world: np.ndarray  # (H, N, 3) m: the LED positions the hypothesis assigns
    use_imu: np.ndarray  # (H,) bool
    free_focal: np.ndarray  # (H,) bool: estimate the focal length the frame has fixed
    kind: np.ndarray  # (H,) int, one of BASE ... NO_IMU
    a: np.ndarray  # (H,) int: first LED slot concerned (-1: none)
    b: np.ndarray  # (H,) int: second slot (drop2, exchange) (-1: none)
    alt_id: np.ndarray  # (H,) int: the alternative ID (-1: none)
    decoder_loglik: np.ndarray  # (H,) decoder log-likelihood of the hypothesis' IDs vs the decoded ones

    def __len__(self):
        return len(self.frame)

    def take(self, idx) -> Hypotheses:
        return Hypotheses(**{k: v[idx] for k, v in dataclasses.asdict(self).items()})


def _concat(parts: list[Hypotheses]) -> Hypotheses:
    return Hypotheses(**{k: np.concatenate([getattr(p, k) for p in parts]) for k in Hypotheses.__dataclass_fields__})


def _empty_like(n_leds: int) -> Hypotheses:
    z, b = np.zeros(0, int), np.zeros(0, bool)
    return Hypotheses(z, np.zeros((0, n_leds), bool), np.zeros((0, n_leds, 3)), b, b, z, z, z, z, np.zeros(0))


def _make(frame, mask, world, use_imu, kind, a, b, alt_id, dll, free_focal=False) -> Hypotheses:
    H = len(frame)
    full = lambda v, dt: np.broadcast_to(np.asarray(v, dt), (H,)).copy()
    return Hypotheses(
        np.asarray(frame, int),
        np.asarray(mask, bool),
        np.asarray(world, float),
        full(use_imu, bool),
        full(free_focal, bool),
        full(kind, int),
        full(a, int),
        full(b, int),
        full(alt_id, int),
        full(dll, float),
    )


def generate(
    frames: np.ndarray,
    mask: np.ndarray,
    world: np.ndarray,
    has_imu: np.ndarray,
    *,
    estimate_focal: bool,
    alternatives: list[list[tuple[int, np.ndarray, float]]] | None = None,
    can_free_focal: bool = False,
    consensus: tuple[np.ndarray, np.ndarray] | None = None,
) -> Hypotheses:
    """Hypotheses for the frames ``frames`` (indices into mask (F, N), world (F, N, 3), has_imu (F,)).

    alternatives: per frame (indexed like mask), a list of (slot, world position (3,) of the
    alternative ID, decoder log-likelihood <= 0, alt ID) for IDs not otherwise in the frame.
    can_free_focal: the focal length is fixed and the solver can estimate it instead.
    consensus: (frame (K,) indices into mask, mask (K, N) bool) consensus sets of minimal-set seeds
    (:func:`occjax.geometry.minimal.consensus_sets`); those of ``frames`` that leave out at least
    :data:`MIN_CONSENSUS_OUTLIERS` LEDs and keep enough to be tested become hypotheses."""
    frames = np.asarray(frames, int)
    N = mask.shape[1]
    parts = [_empty_like(N)]
    if frames.size == 0:
        return parts[0]
    M, W, I = mask[frames], world[frames], has_imu[frames]
    n_valid = M.sum(1)
    need = np.array([min_leds(estimate_focal, bool(h)) for h in I])
    slots = np.arange(N)

    parts.append(_make(frames, M, W, I, BASE, -1, -1, -1, 0.0))  # as decoded (the scale of the others)

    # drop one LED: (F', N) candidates, kept where the slot is valid and enough LEDs remain
    drop = M[:, None, :] & (slots[None, :, None] != slots[None, None, :])  # (F', N, N)
    ok = M & (n_valid[:, None] - 1 >= need[:, None])
    f_i, s_i = np.nonzero(ok)
    if f_i.size:
        parts.append(_make(frames[f_i], drop[f_i, s_i], W[f_i], I[f_i], DROP, s_i, -1, -1, 0.0))

    # drop two / exchange two: all pairs i < j of valid slots
    pi, pj = np.triu_indices(N, 1)
    pair_ok = M[:, pi] & M[:, pj]  # (F', P)
    f_p, p_k = np.nonzero(pair_ok & (n_valid[:, None] - 2 >= need[:, None]))
    if f_p.size:
        m2 = M[f_p].copy()
        m2[np.arange(f_p.size), pi[p_k]] = False
        m2[np.arange(f_p.size), pj[p_k]] = False
        parts.append(_make(frames[f_p], m2, W[f_p], I[f_p], DROP2, pi[p_k], pj[p_k], -1, 0.0))
    # a changed assignment on a minimal set is always fitted (P3P): only priors would test it
    vision_testable = n_valid >= min_leds(estimate_focal, False)
    f_x, x_k = np.nonzero(pair_ok & vision_testable[:, None])
    if f_x.size:
        wx = W[f_x].copy()
        r = np.arange(f_x.size)
        wx[r, pi[x_k]], wx[r, pj[x_k]] = W[f_x, pj[x_k]], W[f_x, pi[x_k]]
        parts.append(_make(frames[f_x], M[f_x], wx, I[f_x], EXCHANGE, pi[x_k], pj[x_k], -1, 0.0))

    # the IMU is wrong (only where there is one and vision alone is testable)
    f_n = np.nonzero(I & (n_valid >= min_leds(estimate_focal, False)))[0]
    if f_n.size:
        parts.append(_make(frames[f_n], M[f_n], W[f_n], False, NO_IMU, -1, -1, -1, 0.0))

    # the fixed focal length is wrong (testable with one more parameter)
    f_f = np.nonzero(n_valid >= need + (0 if estimate_focal else 1))[0] if can_free_focal and not estimate_focal else []
    if len(f_f):
        parts.append(_make(frames[f_f], M[f_f], W[f_f], I[f_f], FREE_FOCAL, -1, -1, -1, 0.0, free_focal=True))

    # three or more LEDs wrong: a minimal-set seed's consensus set
    if consensus is not None and len(consensus[0]):
        pos = {int(fr): k for k, fr in enumerate(frames)}
        cf, cm = np.asarray(consensus[0], int), np.asarray(consensus[1], bool)
        k = np.array([pos.get(int(fr), -1) for fr in cf], int)
        sel = k >= 0
        k, cm = k[sel], cm[sel]
        cm = cm & M[k]
        keep = ((M[k] & ~cm).sum(1) >= MIN_CONSENSUS_OUTLIERS) & (cm.sum(1) >= need[k])
        k, cm = k[keep], cm[keep]
        if k.size:
            parts.append(_make(frames[k], cm, W[k], I[k], CONSENSUS, -1, -1, -1, 0.0))

    # another ID the decoder considered, for one LED
    if alternatives is not None:
        rows = [
            (k, s, w, ll, aid)
            for k, fr in enumerate(frames)
            if vision_testable[k]
            for (s, w, ll, aid) in alternatives[fr]
            if M[k, s]
        ]
        if rows:
            k = np.array([r[0] for r in rows])
            s = np.array([r[1] for r in rows])
            wa = W[k].copy()
            wa[np.arange(k.size), s] = np.array([r[2] for r in rows])
            dll = np.minimum(0.0, np.array([r[3] for r in rows], float))
            aid = np.array([r[4] for r in rows])
            parts.append(_make(frames[k], M[k], wa, I[k], ALTERNATIVE, s, -1, aid, dll))
    return _concat(parts)


def loglik(h: Hypotheses, led_loglik, prior_loglik, frame_mask, image_area_px2: float, focal_px=None) -> np.ndarray:
    """(H,) log-likelihood of each hypothesis: its used LEDs' and priors' Gaussian log-densities
    (``led_loglik`` (H, N) and ``prior_loglik`` (H,) from the check at its solution), an outlier
    density for every LED of the frame (``frame_mask`` (F, N)) it leaves out, a uniform attitude
    when it drops the IMU, a log-uniform focal (at ``focal_px`` (H,)) when it frees the focal
    length, and the decoder's log-likelihood of its IDs."""
    led = np.where(h.mask, np.asarray(led_loglik), 0.0).sum(1)
    n_out = (frame_mask[h.frame] & ~h.mask).sum(1)
    imu_dropped = h.kind == NO_IMU
    return (
        led
        + np.asarray(prior_loglik)
        - n_out * math.log(image_area_px2)
        + np.where(imu_dropped, LOG_UNIFORM_ATTITUDE, 0.0)
        + np.where(
            h.free_focal, log_uniform_focal(np.where(h.free_focal, 1.0 if focal_px is None else focal_px, 1.0)), 0.0
        )
        + h.decoder_loglik
    )


def best_per_frame(frame: np.ndarray, score: np.ndarray, passed: np.ndarray, n_frames: int):
    """Per frame: index of the highest-scoring passing hypothesis (-1: none) and of the highest
    scoring one overall (-1: no hypothesis). Vectorised: a lexicographic sort, first per frame."""
    best_pass = np.full(n_frames, -1)
    best_any = np.full(n_frames, -1)
    s = np.where(np.isfinite(score), score, -np.inf)
    for sel, out in ((passed, best_pass), (np.ones_like(passed), best_any)):
        idx = np.flatnonzero(sel)
        if idx.size == 0:
            continue
        order = idx[np.lexsort((-s[idx], frame[idx]))]
        fr = frame[order]
        first = np.r_[True, fr[1:] != fr[:-1]]
        out[fr[first]] = order[first]
    return best_pass, best_any


@dataclasses.dataclass
class SearchResult:
    """What :func:`search` found. Arrays over hypotheses (H) or over all F frames of the recording."""

    h: Hypotheses
    sol: dict | None  # the caller's solution arrays (H, ...), ``status`` names
    chk: object  # FixCheck of numpy arrays (H,)
    R_cw: np.ndarray | None  # (H, 3, 3)
    score: np.ndarray  # (H,) log-likelihood (-inf: did not solve)
    chosen: np.ndarray  # (F,) best passing hypothesis, else best that solved; -1: none
    passed: np.ndarray  # (F,) bool: ``chosen`` passes the check
    rival: np.ndarray  # (F,) a passing hypothesis about as likely whose position differs (-1: none)


def search(
    frames,
    mask,
    world,
    imu_sigma,
    *,
    estimate_focal,
    solve_check,
    image_area_px2,
    alternatives=None,
    alpha=1e-3,
    focal_fixed=None,
    consensus=None,
) -> SearchResult:
    """Generate, solve, check and score the hypotheses of ``frames``; pick one per frame.

    mask (F, N), world (F, N, 3), imu_sigma (F,) rad (inf: no IMU). solve_check(h: Hypotheses) ->
    (solution dict with ``status`` names, ``position`` (H, 3) and ``sigma`` (H, 3); FixCheck of
    numpy arrays (H,) whose ``imu_residual_rad`` is against the measured IMU even where the
    hypothesis drops it; R_cw (H, 3, 3); (H, N) log-density of the frame's LEDs *as decoded* at
    the hypothesis' pose): the caller's solver and :mod:`occjax.geometry.check`; ``free_focal``
    hypotheses are solved with the focal length estimated, and their solution dict has
    ``focal`` and ``sigma_focal``. focal_fixed: the frames' fixed focal length (px), if any.
    consensus: minimal-set consensus sets (frame (K,), mask (K, N)), see :func:`generate`.

    A hypothesis that leaves data out must leave out what its own solution does not explain: each
    dropped LED (dropped IMU, freed focal) must be more likely an outlier than an inlier at its pose
    (for the focal: the fixed value under the freed estimate and its sigma). The kept
    hypothesis has a *rival* when another passing one has a likelihood within a factor 1 / alpha
    of it and a position more than 5 sigma away (e.g. a symmetric LED layout where two different
    swaps explain the frame): the data cannot tell them apart."""
    has_imu = np.isfinite(imu_sigma)
    h = generate(
        frames,
        mask,
        world,
        has_imu,
        estimate_focal=estimate_focal,
        alternatives=alternatives,
        can_free_focal=focal_fixed is not None,
        consensus=consensus,
    )
    F = mask.shape[0]
    none = np.full(F, -1)
    if len(h) == 0:
        return SearchResult(h, None, None, None, np.zeros(0), none, np.zeros(F, bool), none)
    sol, chk, R, frame_ll = solve_check(h)
    solved = np.asarray(sol["status"]) == "ok"
    log_outlier = -math.log(image_area_px2)
    unexplained = ~np.any(mask[h.frame] & ~h.mask & (frame_ll > log_outlier), axis=1)
    sig = np.where(has_imu[h.frame], imu_sigma[h.frame], 1.0)
    imu_ll = -0.5 * np.sum((chk.imu_residual_rad / sig[:, None]) ** 2, 1) - math.log(2 * math.pi) - 2 * np.log(sig)
    unexplained &= (h.kind != NO_IMU) | (imu_ll < LOG_UNIFORM_ATTITUDE)
    if focal_fixed is not None:
        sf = np.where(h.free_focal, np.nan_to_num(sol["sigma_focal"], nan=np.inf), 1.0)
        z = (np.asarray(sol["focal"]) - focal_fixed) / np.maximum(sf, 1e-12)
        fixed_ll = -0.5 * z**2 - 0.5 * math.log(2 * math.pi) - np.log(np.maximum(sf, 1e-12))
        unexplained &= ~h.free_focal | (fixed_ll < log_uniform_focal(focal_fixed))
    ok = solved & chk.passed & unexplained
    ll = loglik(h, chk.led_loglik, chk.prior_loglik, mask, image_area_px2, sol["focal"])
    score = np.where(solved, ll, -np.inf)
    best_pass, best_any = best_per_frame(h.frame, score, ok, F)
    best_any = np.where(np.isfinite(score[np.maximum(best_any, 0)]), best_any, -1)
    chosen = np.where(best_pass >= 0, best_pass, best_any)
    c = best_pass[h.frame]
    cc = np.maximum(c, 0)
    with np.errstate(over="ignore", invalid="ignore"):  # hypotheses that did not solve: inf / nan
        dist = np.linalg.norm(sol["position"] - sol["position"][cc], axis=1)
    near = score >= score[cc] + math.log(alpha)
    far = dist > 5 * np.linalg.norm(np.nan_to_num(sol["sigma"][cc], nan=np.inf), axis=1)
    rivals = np.flatnonzero(ok & (c >= 0) & near & far)
    rival = none.copy()
    rival[h.frame[rivals]] = rivals
    return SearchResult(h, sol, chk, R, score, chosen, best_pass >= 0, rival)


def describe(kind: int, a: int, b: int, alt_id: int, ids: list[int], dropped_residual_px: dict[int, float]):
    """(rejected_leds [{"id", "reason"}], rejected_priors [names]) of one hypothesis for a frame
    whose LED slots carry ``ids``; dropped_residual_px: slot -> residual of a dropped LED at the
    hypothesis' pose (px)."""
    res = lambda s: f"residual {dropped_residual_px.get(s, float('nan')):.1f} px"
    if kind == DROP:
        return [{"id": ids[a], "reason": res(a)}], []
    if kind == DROP2:
        return [{"id": ids[a], "reason": res(a)}, {"id": ids[b], "reason": res(b)}], []
    if kind == EXCHANGE:
        return [
            {"id": ids[a], "reason": f"swapped with {ids[b]}"},
            {"id": ids[b], "reason": f"swapped with {ids[a]}"},
        ], []
    if kind == ALTERNATIVE:
        return [{"id": ids[a], "reason": f"fits as ID {alt_id}"}], []
    if kind == NO_IMU:
        return [], ["imu"]
    if kind == FREE_FOCAL:
        return [], ["focal"]
    if kind == CONSENSUS:
        return [
            {"id": ids[s], "reason": res(s) + " (outside the consensus set)"} for s in sorted(dropped_residual_px)
        ], []
    return [], []

"""Every fix of ``occjax locate`` / ``fit`` is tested against the noise it assumes, and repaired or
flagged when it fails: the glue between :mod:`occjax.locate` and the model check
(:mod:`occjax.geometry.check`) and hypothesis search (:mod:`occjax.geometry.hypotheses`).

Per frame it adds to the locate result: ``chi2``, ``dof``, ``p_value`` (of the kept solution),
``status_reason`` (why the status is what it is: repaired / inconsistent / ambiguous /
untestable, None for a plain ``ok``), ``rejected_leds`` ([{"id", "reason"}]) and
``rejected_priors`` (["imu"]). Derivation and measured behaviour: docs/model-check.md.
"""

from __future__ import annotations

import jax
import numpy as np

from occjax.geometry import hypotheses as hyp
from occjax.geometry.camera import NoDistortion
from occjax.geometry.check import ALPHA, check_solutions, led_loglik_at, observations, variance_factor

NO_CHECK = {
    "chi2": None,
    "dof": None,
    "p_value": None,
    "status_reason": None,
    "rejected_leds": [],
    "rejected_priors": [],
    "sigma_scale": None,
}
"""The check fields of a frame without a fix (skipped, too few LEDs)."""

FOCAL_CONFLICT_RATIO = 2.0
RETRY_STATUSES = ("not_converged", "behind_camera", "nonfinite")  # solver failures a faulty LED can cause


def decoder_alternatives(dec, ids, led_map, top=3):
    """Per frame: (slot, world position, decoder log-likelihood, ID) of other map IDs the decoder
    considered for each LED, not otherwise in the frame. Per-LED ``alternatives`` are
    [[id, log-likelihood relative to the best], ...]; without them the track's [[id, posterior], ...]."""
    tracks = {t["track"]: t for t in dec.tracks}
    out = []
    for fr, keys in zip(dec.frames, ids, strict=True):
        rows = []
        by_id = {d.get("id"): d for d in fr["leds"] if d.get("id") is not None}
        for slot, i in enumerate(keys):
            d = by_id.get(i, {})
            if "alternatives" in d:
                alts = [(a, float(ll)) for a, ll in d["alternatives"]]
            else:
                post = [(a, float(p)) for a, p in tracks.get(d.get("track"), {}).get("alternatives") or []]
                own = max([p for a, p in post if a == i] + [1e-300])
                alts = [(a, float(np.log(max(p, 1e-300) / own))) for a, p in post]
            alts = [(a, ll) for a, ll in alts if a is not None and a != i and a in led_map and a not in keys]
            rows += [(slot, np.asarray(led_map[a], float), ll, int(a)) for a, ll in alts[:top]]
        out.append(rows)
    return out


MIN_FOV_DEG, MAX_FOV_DEG = 5.0, 170.0
"""Horizontal fields of view outside this range are no phone or webcam lens (a 10x periscope
telephoto is ~9 deg; a pinhole model cannot describe > 170 deg)."""


def focal_conflict(rec, intr, msgs) -> str | None:
    """What the recording says against a fixed focal length (``--focal-px`` / calibration): more
    than 2x from its own ``camera.fx``, or a field of view no camera of this kind has. The image
    cannot show a wrong focal length (for a near-level camera f / depth is all it measures), so
    every fix of the recording is flagged with this reason (also appended to ``msgs``)."""
    if intr.focal_px is None or intr.source == "recording camera.fx":
        return None
    fov = float(np.rad2deg(2 * np.arctan(rec.width / (2 * intr.focal_px))))
    fx = rec.camera.get("fx")
    ratio = None if fx is None else intr.focal_px / float(fx)
    if ratio is not None and not 1 / FOCAL_CONFLICT_RATIO <= ratio <= FOCAL_CONFLICT_RATIO:
        what = f"is {ratio:.3g}x the recording's camera.fx {float(fx):g} px"
    elif not MIN_FOV_DEG <= fov <= MAX_FOV_DEG:
        what = f"gives a {fov:.3g} deg horizontal field of view over {rec.width} px: no phone or webcam lens"
    else:
        return None
    reason = (
        f"focal length {intr.focal_px:g} px ({intr.source}) {what}; "
        "a wrong focal length scales the distance to the LEDs without changing the image"
    )
    msgs.append(reason)
    return reason


def check_and_repair(
    sol,
    pts,
    world,
    mask,
    ids,
    imu_rp,
    imu_sigma,
    *,
    solve,
    pixel_sigma,
    focal_prior=None,
    estimate_focal: bool,
    position_only: bool,
    image_area_px2: float,
    alternatives=None,
    conflict: str | None = None,
    alpha: float = ALPHA,
    msgs: list | None = None,
    focal_fixed: float | None = None,
    distortion=None,
) -> list[dict]:
    """Model check of F fixes and, where one fails, the hypothesis search; then the recording's
    variance factor of the pixel noise (:func:`occjax.geometry.check.variance_factor` over
    vision-only fits of every frame's kept LEDs): where the residuals as a whole exceed the noise
    model, every frame's reported sigma is scaled by it (``sigma_scale``, and the reason says so).
    The statuses stay those of the model's own noise: a fault every frame shares (a wrong focal
    length, a moved LED seen in every frame) inflates the residuals like an underestimated noise,
    and re-testing at the inflated noise would pass it.

    sol: the solver's arrays (``position`` (F, 3), ``sigma``, ``focal``, ``cx``, ``cy``, ``rvec``
    (NaN for position-only fixes), ``rms``, ``status`` names), updated in place to the kept
    hypothesis (and ``sol["kept"]``: the ``mask``, ``world`` and ``imu_sigma`` each kept fix uses); pts (F, N, 2), world (F, N, 3), mask (F, N), ids (per frame, per slot),
    imu_rp (F, 2), imu_sigma (F,) (inf: none); pixel_sigma: px, or (F, N, 2, 2) per-LED centre
    covariances px^2; solve(points, world, mask, imu_rp, imu_sigma, pixel_sigma, free_focal) -> the
    same arrays for a batch (pixel_sigma as given, the batch's rows of it when per LED; free_focal:
    estimate the focal length, with ``sigma_focal``). conflict: a reason that flags every fix (a
    focal length against the recording's). focal_fixed: the fixed focal length (px) a
    ``free_focal`` hypothesis may reject. Returns per frame the check fields (:data:`NO_CHECK`). distortion: the lens the solver modelled
    (:class:`occjax.geometry.camera.AbstractDistortion`, None: pinhole)."""
    lens = NoDistortion() if distortion is None else distortion
    F = len(ids)
    if F == 0:
        return []

    def check(points, w, m, rp, sg, s, free=False, noise=pixel_sigma):
        """Check solutions ``s`` of frames (points, w, m, rp, sg) with their pixel ``noise``; free:
        the focal was estimated."""
        o = observations(points, w, m, noise, rp, sg, None if free else focal_prior)
        rv = None if position_only else s["rvec"]
        return check_solutions(s["position"], rv, s["focal"], s["cx"], s["cy"], o, estimate_focal or free, alpha, lens)

    chk, _ = check(pts, world, mask, imu_rp, imu_sigma, sol)
    n_valid = np.maximum(mask.sum(1), 1)
    sol["rms"] = np.where(np.isfinite(sol["rms"]), sol["rms"], np.sqrt(np.sum(chk.led_residual_px**2, 1) / n_valid))
    status = np.array(sol["status"], dtype=object)
    solved = status == "ok"
    retry = np.isin(status, RETRY_STATUSES) & (mask.sum(1) >= 4)
    todo = (solved & ~chk.passed & (chk.dof > 0)) | retry

    def solve_check_part(h, free):
        P, RP = pts[h.frame], imu_rp[h.frame]
        SG = np.where(h.use_imu, imu_sigma[h.frame], np.inf)
        noise = _rows(pixel_sigma, h.frame)
        s = solve(P, h.world, h.mask, RP, SG, noise, free)
        c, R = check(P, h.world, h.mask, RP, SG, s, free, noise)
        as_decoded = observations(P, world[h.frame], mask[h.frame], noise, RP, SG, focal_prior)
        return s, c, R, led_loglik_at(s["position"], R, s["focal"], s["cx"], s["cy"], as_decoded, lens)

    def solve_check(h):
        parts = [
            (idx, solve_check_part(h.take(idx), free))
            for free in (False, True)
            if (idx := np.flatnonzero(h.free_focal == free)).size
        ]
        return _merge(len(h), parts)

    consensus = _consensus(
        np.flatnonzero(todo), sol, pts, world, mask, imu_sigma, pixel_sigma, estimate_focal, image_area_px2, alpha
    )
    found = hyp.search(
        np.flatnonzero(todo),
        mask,
        world,
        imu_sigma,
        estimate_focal=estimate_focal,
        solve_check=solve_check,
        image_area_px2=image_area_px2,
        alternatives=alternatives,
        alpha=alpha,
        focal_fixed=focal_fixed,
        consensus=consensus,
    )
    level = alpha / 3
    out = []
    for k in range(F):
        fields = dict(NO_CHECK, rejected_leds=[], rejected_priors=[])
        c = _pick(chk, k)
        if np.isfinite(c["chi2"]) and (solved[k] or todo[k]):
            fields.update(chi2=float(c["chi2"]), dof=int(c["dof"]), p_value=_num(c["p_value"]), sigma_scale=1.0)
        if solved[k] and c["dof"] <= 0:
            sol["status"][k] = "untestable"
            fields["status_reason"] = f"no redundancy: {len(ids[k])} LEDs and the priors determine the fix exactly"
        elif todo[k]:
            _resolve(k, sol, fields, found, pts, world, mask, ids, verdict(c, ids[k], level), solved[k], level)
        elif solved[k] and c["undetermined"] > 0:
            # 3 LEDs on a line: its rows leave the rotation about the line free, their one dof tests
            # only that the images are collinear; the fix there is the recording's (the smoothed
            # trajectory's neighbours), which this frame cannot test
            sol["status"][k] = "untestable"
            fields["status_reason"] = (
                f"{len(ids[k])} LEDs leave {int(c['undetermined'])} of the pose's parameters free (LEDs on a line): "
                "the recording's neighbouring frames determine them, which this frame's LEDs cannot test"
            )
        if conflict and sol["status"][k] in ("ok", "untestable", "ambiguous"):
            sol["status"][k] = "inconsistent"
            fields["status_reason"] = conflict
        out.append(fields)
    imu_note = imu_contradiction(chk, level, solved | todo)
    if imu_note and msgs is not None:
        msgs.append(imu_note)
    kept_mask, kept_world, kept_imu = mask & solved[:, None], world.copy(), np.asarray(imu_sigma, float).copy()
    for k in np.flatnonzero(todo & found.passed):
        j = found.chosen[k]
        kept_mask[k], kept_world[k] = found.h.mask[j], found.h.world[j]
        kept_imu[k] = kept_imu[k] if found.h.use_imu[j] else np.inf
    sol["kept"] = {"mask": kept_mask, "world": kept_world, "imu_sigma": kept_imu}  # the LEDs and IMU each fix uses
    s2, p = _pixel_variance_factor(pts, kept_world, kept_mask, solve, check, pixel_sigma, estimate_focal, alpha)
    if s2 < 0 and msgs is not None:
        msgs.append(
            f"the recording's residuals exceed the noise model {-s2:.3g}x in chi2 (binomial p {p:.2g}): "
            "too much for a noise level (a fault most frames share: units, LED map, intrinsics?); sigma not scaled"
        )
    if s2 <= 1.0:
        return out
    scale = float(np.sqrt(s2))
    sol["sigma"] = sol["sigma"] * scale
    if sol.get("cov") is not None:  # the covariance the locate result reports, scaled alike
        sol["cov"] = sol["cov"] * s2
    note = (
        f"the recording's residuals exceed the noise model (median chi2 / its median {s2:.3g}, "
        f"binomial p {p:.2g}): sigma scaled by {scale:.3g}"
    )
    if msgs is not None:
        msgs.append(note)
    for f in out:
        f["sigma_scale"] = scale
        f["status_reason"] = f"{f['status_reason']}; {note}" if f["status_reason"] else note
    return out


def imu_contradiction(chk, level, fixed) -> str | None:
    """One line for the recording when the IMU's roll/pitch fail their own test (block statistic of
    :func:`occjax.geometry.check.check_fix`, at ``level``) in some frames that have a fix
    (``fixed`` (F,) bool): how many, and by how much (median over those frames). None when none do."""
    testable = fixed & (np.asarray(chk.imu_dof) > 0)
    bad = testable & (np.asarray(chk.imu_p) < level)
    if not bad.any():
        return None
    d = np.rad2deg(np.median(np.asarray(chk.imu_residual_rad)[bad], 0))
    return (
        f"the IMU's roll/pitch contradict the vision fix beyond their sigma in {int(bad.sum())} of "
        f"{int(testable.sum())} testable frames (fitted - IMU, median: roll {d[0]:.2f}, pitch {d[1]:.2f} deg): "
        "an IMU bias or misalignment, wrong units or axes, or motion during the read-out the per-frame model leaves out"
    )


def _consensus(frames, sol, pts, world, mask, imu_sigma, pixel_sigma, estimate_focal, image_area_px2, alpha):
    """Minimal-set consensus sets (:func:`occjax.geometry.minimal.consensus_sets`) of the frames
    that could have three wrong LEDs and still be tested: (frame (K,), mask (K, N))."""
    from occjax.geometry.minimal import consensus_sets

    need = np.array([hyp.min_leds(estimate_focal, bool(h)) for h in np.isfinite(imu_sigma[frames])], int)
    frames = frames[mask[frames].sum(1) >= need + hyp.MIN_CONSENSUS_OUTLIERS]
    if not frames.size:
        return None
    f = np.asarray(sol["focal"], float)
    ok = np.isfinite(f) & (f > 0)
    start = float(np.median(f[ok])) if ok.any() else float(np.sqrt(image_area_px2))
    f = np.where(ok, f, start)
    F = len(pts)
    o = observations(pts, world, mask, pixel_sigma, np.zeros((F, 2)), np.full(F, np.inf))
    rows, masks, _ = consensus_sets(
        o, frames, f, sol["cx"], sol["cy"], estimate_focal=estimate_focal, image_area_px2=image_area_px2, alpha=alpha
    )
    return rows, masks


def _pixel_variance_factor(pts, world, mask, solve, check, pixel_sigma, estimate_focal, alpha):
    """The recording's variance factor of the *pixel* noise: from vision-only fits (no IMU: an IMU
    fault must not look like pixel noise) of each frame's kept LEDs (a rejected LED neither)."""
    F = len(pts)
    use = mask.sum(1) >= hyp.min_leds(estimate_focal, False)
    if use.sum() < 1:
        return 1.0, 1.0
    none = np.full(int(use.sum()), np.inf)
    rp = np.zeros((int(use.sum()), 2))
    noise = _rows(pixel_sigma, use)
    s = solve(pts[use], world[use], mask[use], rp, none, noise, False)
    c, _ = check(pts[use], world[use], mask[use], rp, none, s, False, noise)
    solved = np.asarray(s["status"]) == "ok"
    chi2, dof = np.full(F, np.nan), np.zeros(F)
    chi2[np.flatnonzero(use)[solved]], dof[np.flatnonzero(use)[solved]] = c.chi2[solved], c.dof[solved]
    return variance_factor(chi2, dof, alpha)


def _rows(pixel_sigma, frames):
    """The pixel noise of some frames: a scalar sigma as it is, per-LED covariances (F, N, 2, 2) at
    rows ``frames`` (indices or a mask)."""
    return pixel_sigma[frames] if np.ndim(pixel_sigma) else pixel_sigma


def _resolve(k, sol, fields, found, pts, world, mask, ids, before, solved, level):
    """Frame k failed its check (or its solve): take the search's hypothesis and say why."""
    j = found.chosen[k]
    if j < 0 or not (found.passed[k] or solved):
        if solved:
            sol["status"][k] = "inconsistent"
            fields["status_reason"] = f"{before}; no hypothesis to try"
        return
    hs = found.sol
    _take(sol, k, found, j)
    cj = _pick(found.chk, j)
    fields.update(chi2=float(cj["chi2"]), dof=int(cj["dof"]), p_value=_num(cj["p_value"]))
    rej, pri = _describe(found, j, ids[k], pts[k], world[k], mask[k])
    fields.update(rejected_leds=rej, rejected_priors=pri)
    what = _what(rej, pri)
    if not found.passed[k]:
        sol["status"][k] = "inconsistent"
        best = f"; best hypothesis ({what}) still fails: {verdict(cj, ids[k], level)}" if what else ""
        fields["status_reason"] = f"{before}{best}"
        return
    r = found.rival[k]
    if r >= 0:
        other = _what(*_describe(found, r, ids[k], pts[k], world[k], mask[k]))
        d = float(np.linalg.norm(hs["position"][r] - hs["position"][j]))
        sol["status"][k] = "ambiguous"
        fields["status_reason"] = (
            f"ambiguous: {what or 'as decoded'} and {other or 'as decoded'} explain the frame equally well, "
            f"{d:.2f} m apart; before: {before}"
        )
        return
    sol["status"][k] = "ok"
    fields["status_reason"] = f"repaired ({what or 'as solved'}); before: {before}"


def _merge(n, parts):
    """Solutions, checks, rotations and log-densities of hypothesis subsets [(indices, (s, c, R, ll))]
    -> the same for all n hypotheses in order."""
    idx0, (s0, c0, R0, l0) = parts[0]
    s = {k: np.empty((n,) + np.shape(v)[1:], dtype=np.asarray(v).dtype) for k, v in s0.items()}
    c = jax.tree_util.tree_map(lambda a: np.empty((n,) + a.shape[1:], a.dtype), c0)
    R, ll = np.empty((n, 3, 3)), np.empty((n,) + l0.shape[1:])
    for idx, (si, ci, Ri, li) in parts:
        for k in s:
            s[k][idx] = np.asarray(si[k])
        jax.tree_util.tree_map(lambda a, b, idx=idx: a.__setitem__(idx, b), c, ci)
        R[idx], ll[idx] = Ri, li
    return s, c, R, ll


def _what(rej, pri) -> str:
    return "; ".join([f"LED {r['id']} {r['reason']}" for r in rej] + [f"{p} rejected" for p in pri])


def _describe(found, j, ids, pts, world, mask):
    h = found.h
    dropped = _dropped_residuals(found, j, pts, world, mask)
    return hyp.describe(int(h.kind[j]), int(h.a[j]), int(h.b[j]), int(h.alt_id[j]), ids, dropped)


def _pick(chk, k) -> dict:
    return {f: np.asarray(getattr(chk, f))[k] for f in chk.__dataclass_fields__}


def _num(x):
    x = float(x)
    return x if np.isfinite(x) else None


def verdict(c, ids, level) -> str:
    """One line for a frame's check (a dict of FixCheck fields): the global test, the worst LED,
    the priors that fail their own test at ``level``."""
    parts = [f"chi2 {float(c['chi2']):.1f} for {int(c['dof'])} dof (p {float(c['p_value']):.2g})"]
    m = c["led_dof"] > 0
    if m.any():
        w = int(np.argmax(np.where(m, c["led_stat"], -np.inf)))
        if w < len(ids):
            px, p = float(c["led_residual_px"][w]), float(c["led_p"][w])
            parts.append(f"largest residual LED {ids[w]} {px:.2f} px (p {p:.2g})")
    if c["imu_dof"] > 0 and c["imu_p"] < level:
        d = np.rad2deg(c["imu_residual_rad"])
        parts.append(
            f"IMU contradicts vision: roll/pitch off by ({d[0]:.2f}, {d[1]:.2f}) deg (p {float(c['imu_p']):.2g})"
        )
    if c["focal_dof"] > 0 and c["focal_p"] < level:
        parts.append(f"focal prior contradicts vision (p {float(c['focal_p']):.2g})")
    return ", ".join(parts)


def _take(sol, k, found, j):
    """Frame k of ``sol`` := hypothesis j's solution."""
    hs = found.sol
    for key in ("position", "sigma", "focal", "rvec", "tvec", "cov"):
        if sol.get(key) is not None and hs.get(key) is not None:
            sol[key][k] = hs[key][j]
    rms = hs["rms"][j]
    sol["rms"][k] = rms if np.isfinite(rms) else np.sqrt(np.mean(found.chk.led_residual_px[j][found.h.mask[j]] ** 2))


def _dropped_residuals(found, j, pts, world, mask) -> dict[int, float]:
    """slot -> |projection - measurement| px at hypothesis j's pose, for the frame's LEDs it leaves out."""
    hs, R = found.sol, found.R_cw[j]
    C, f, c = hs["position"][j], hs["focal"][j], np.array([hs["cx"][j], hs["cy"][j]])
    out = {}
    for s in np.flatnonzero(mask & ~found.h.mask[j]):
        Xc = R @ (world[s] - C)
        out[int(s)] = float(np.linalg.norm(f * Xc[:2] / Xc[2] + c - pts[s]))
    return out

"""Every fix of ``occjax locate`` / ``fit`` is tested against the noise it assumes, and repaired or
flagged when it fails: the glue between :mod:`occjax.locate` and the model check
(:mod:`occjax.geometry.check`) and hypothesis search (:mod:`occjax.geometry.hypotheses`).

Per frame it adds to the locate result: ``chi2``, ``dof``, ``p_value`` (of the kept solution),
``status_reason`` (why the status is what it is: repaired / inconsistent / ambiguous /
untestable, None for a plain ``ok``), ``rejected_leds`` ([{"id", "reason"}]) and
``rejected_priors`` (["imu"]). Derivation and measured behaviour: docs/model-check.md.
"""

from __future__ import annotations

import numpy as np

from occjax.geometry import hypotheses as hyp
from occjax.geometry.check import ALPHA, check_solutions, led_loglik_at, observations

NO_CHECK = {
    "chi2": None,
    "dof": None,
    "p_value": None,
    "status_reason": None,
    "rejected_leds": [],
    "rejected_priors": [],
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


def focal_conflict(rec, intr, msgs) -> str | None:
    """A fixed focal length (``--focal-px`` / calibration) more than 2x from the recording's own
    ``camera.fx``: the image cannot show it (f / depth is all it measures for a near-level camera),
    so every fix of the recording is flagged with this reason (also appended to ``msgs``)."""
    fx = rec.camera.get("fx")
    if intr.focal_px is None or fx is None or intr.source == "recording camera.fx":
        return None
    ratio = intr.focal_px / float(fx)
    if 1 / FOCAL_CONFLICT_RATIO <= ratio <= FOCAL_CONFLICT_RATIO:
        return None
    reason = (
        f"focal length {intr.focal_px:g} px ({intr.source}) is {ratio:.3g}x the recording's camera.fx {float(fx):g} px: "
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
) -> list[dict]:
    """Model check of F fixes and, where one fails, the hypothesis search.

    sol: the solver's arrays (``position`` (F, 3), ``sigma``, ``focal``, ``cx``, ``cy``, ``rvec``
    (NaN for position-only fixes), ``rms``, ``status`` names), updated in place to the kept
    hypothesis; pts (F, N, 2), world (F, N, 3), mask (F, N), ids (per frame, per slot),
    imu_rp (F, 2), imu_sigma (F,) (inf: none); pixel_sigma: px, or (F, N, 2, 2) per-LED centre
    covariances px^2; solve(points, world, mask, imu_rp, imu_sigma) -> the
    same arrays for a batch of hypotheses. conflict: a reason that flags every fix (a focal
    length against the recording's). Returns per frame the check fields (:data:`NO_CHECK`)."""
    F = len(ids)
    if F == 0:
        return []

    def check(points, w, m, rp, sg, s, noise=pixel_sigma):
        o = observations(points, w, m, noise, rp, sg, focal_prior)
        rv = None if position_only else s["rvec"]
        return check_solutions(s["position"], rv, s["focal"], s["cx"], s["cy"], o, estimate_focal, alpha)

    chk, _ = check(pts, world, mask, imu_rp, imu_sigma, sol)
    n_valid = np.maximum(mask.sum(1), 1)
    sol["rms"] = np.where(np.isfinite(sol["rms"]), sol["rms"], np.sqrt(np.sum(chk.led_residual_px**2, 1) / n_valid))
    status = np.array(sol["status"], dtype=object)
    solved = status == "ok"
    retry = np.isin(status, RETRY_STATUSES) & (mask.sum(1) >= 4)
    todo = (solved & ~chk.passed & (chk.dof > 0)) | retry

    def solve_check(h):
        P, RP = pts[h.frame], imu_rp[h.frame]
        SG = np.where(h.use_imu, imu_sigma[h.frame], np.inf)
        noise = pixel_sigma[h.frame] if np.ndim(pixel_sigma) else pixel_sigma  # per-LED covariances: the frames'
        s = solve(P, h.world, h.mask, RP, SG)
        c, R = check(P, h.world, h.mask, RP, SG, s, noise)
        as_decoded = observations(P, world[h.frame], mask[h.frame], noise, RP, SG, focal_prior)
        return s, c, R, led_loglik_at(s["position"], R, s["focal"], s["cx"], s["cy"], as_decoded)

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
    )
    level = alpha / 3
    out = []
    for k in range(F):
        fields = dict(NO_CHECK, rejected_leds=[], rejected_priors=[])
        c = _pick(chk, k)
        if np.isfinite(c["chi2"]) and (solved[k] or todo[k]):
            fields.update(chi2=float(c["chi2"]), dof=int(c["dof"]), p_value=_num(c["p_value"]))
        if solved[k] and c["dof"] <= 0:
            sol["status"][k] = "untestable"
            fields["status_reason"] = f"no redundancy: {len(ids[k])} LEDs and the priors determine the fix exactly"
        elif todo[k]:
            _resolve(k, sol, fields, found, pts, world, mask, ids, verdict(c, ids[k], level), solved[k], level)
        if conflict and sol["status"][k] in ("ok", "untestable", "ambiguous"):
            sol["status"][k] = "inconsistent"
            fields["status_reason"] = conflict
        out.append(fields)
    return out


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
    for key in ("position", "sigma", "focal", "rvec"):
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

"""Is a fixed focal length tested by anything? A fix whose position hangs on an untested input is
not ``ok``: it is ``unverified``, and its sigma carries that input's uncertainty.

For a camera parallel to the LED plane the image measures only ``f / depth`` (docs/geometry.md):
a user-given ``--focal-px`` 3x wrong fits such a frame exactly with the camera 3x as far from the
LEDs, and the model check (:mod:`occjax.model_check`) cannot see it. What can test a fixed focal:

- **the recording**: its ``camera.fx`` (EXIF, device database; ``occjax import``), within
  :data:`FOCAL_PRIOR_REL` of it, or a calibration file (``--calibration``); the recording's own
  ``camera.fx`` used as the focal needs no test of its own (it is the recording's statement);
- **the image**: a frame whose free-focal solve measures f to better than :data:`CONFIRM_FRACTION`
  of the focal prior (tilted frames: perspective). There the model check with the fixed focal is
  a real test (a wrong value fails it and the free-focal hypothesis repairs the frame).

Where neither does, each frame with a fix gets status ``unverified`` with the reason ("focal
length untested: ..."). Wherever the focal is fixed but not confirmed by the recording (also on
frames the image confirms), the reported position covariance adds the focal's contribution
``g g^T s_f^2``: ``g = dC/df`` (m/px, the derivative of the fix's camera centre at its
solution, same method: :mod:`occjax.geometry.focal_sensitivity`) and ``s_f`` the focal's sigma
from the prior (``FOCAL_PRIOR_REL f``, or the disagreement with ``camera.fx`` where larger)
combined with the frame's own measurement of it (``1 / s_f^2 = 1 / s_prior^2 + 1 / s_image^2``). Measured effect: docs/model-check.md.
"""

from __future__ import annotations

import numpy as np

FOCAL_PRIOR_REL = 0.10
"""Relative sigma of a user-given focal length nothing has tested: a spec-sheet or EXIF-derived
value (video modes crop or bin the sensor, digital zoom and stabilisation crop it by 10-25 %)."""
CONFIRM_FRACTION = 0.5
"""A frame's image confirms a fixed focal when its own free-focal sigma is at most this fraction
of the prior sigma: then a focal error the check cannot see (< ~3.6 image sigmas at the check's
level) moves the fix by at most ~4 of the sigmas reported (which include the focal's part)."""
STEP_REL = 1e-3  # relative focal step of the reference central difference (finite_difference)


def untested_focal(rec, intr) -> dict | None:
    """The focal prior of a fixed focal length nothing in the recording confirms; None when the
    focal is estimated, comes from the recording's ``camera.fx`` or a calibration file, or agrees
    with ``camera.fx`` within :data:`FOCAL_PRIOR_REL`.

    Returns {"focal_px", "sigma_px" (the prior's sigma), "why" (what the recording says, words)}."""
    f = intr.focal_px
    if f is None or intr.focal_prior is not None or intr.source == "recording camera.fx":
        return None
    if intr.source.startswith("calibration "):
        return None
    if intr.source != "--focal-px":  # shared / estimated over the recording: measured, not given
        return None
    fx = rec.camera.get("fx")
    sigma = FOCAL_PRIOR_REL * f
    if fx is None:
        why = "the recording has no camera.fx and no calibration was given"
    else:
        fx = float(fx)
        if abs(f - fx) <= FOCAL_PRIOR_REL * f:
            return None
        sigma = max(sigma, abs(f - fx))
        why = f"it is {f / fx:.3g}x the recording's camera.fx {fx:g} px (neither confirms the other)"
    return {"focal_px": float(f), "sigma_px": float(sigma), "why": why}


def focal_dependence(sol, pts, world, mask, imu_rp, imu_sigma, noise, focal_px, distortion=None, paper_variant=None):
    """(g (F, 3) m/px: dC/df of each frame's fix at the fixed focal, NaN where it is not defined;
    s_image (F,) px: the frame's own free-focal sigma, inf where the image does not measure f).

    From derivatives at each fix (:mod:`occjax.geometry.focal_sensitivity`: the implicit
    derivative of the joint fix, the forward-mode derivative of the paper pipeline), no re-solve.
    sol: the solver's arrays (``position``, ``rvec``, ``cx``, ``cy``); pts, world, mask, imu_rp,
    imu_sigma: what each fix used; noise: px or (F, N, 2, 2) px^2; paper_variant: the paper
    pipeline's variant for position-only fixes (None: joint fixes)."""
    from occjax.geometry.camera import NoDistortion
    from occjax.geometry.check import observations
    from occjax.geometry.focal_sensitivity import focal_sensitivity

    o = observations(pts, world, mask, noise, imu_rp, imu_sigma)
    paper = None if paper_variant is None else {"points": pts, "imu_rp": imu_rp, "variant": paper_variant}
    lens = NoDistortion() if distortion is None else distortion
    rv = None if paper else sol["rvec"]
    out = focal_sensitivity(sol["position"], rv, focal_px, sol["cx"], sol["cy"], o, lens, paper)
    return out["g"], out["s_image"]


def finite_difference(solve, pts, world, mask, imu_rp, imu_sigma, noise, focal_px):
    """The reference :func:`focal_dependence` is tested against (tests/test_focal_sensitivity.py,
    benchmarks/bench_focal_check.py), not used by ``occjax locate``: every fix re-solved at
    ``F (1 +- STEP_REL)`` (central difference) and once with the focal free. Same returns.

    solve(points, world, mask, imu_rp, imu_sigma, noise, focal) -> solution arrays of
    :func:`occjax.locate.solve_frames` (focal: a fixed value in px, or None: estimated per frame)."""
    h = STEP_REL * focal_px
    up = solve(pts, world, mask, imu_rp, imu_sigma, noise, focal_px + h)
    down = solve(pts, world, mask, imu_rp, imu_sigma, noise, focal_px - h)
    ok = (np.asarray(up["status"]) == "ok") & (np.asarray(down["status"]) == "ok")
    g = np.where(ok[:, None], (np.asarray(up["position"]) - np.asarray(down["position"])) / (2 * h), np.nan)
    free = solve(pts, world, mask, imu_rp, imu_sigma, noise, None)
    s = np.asarray(free["sigma_focal"], float)
    measured = (np.asarray(free["status"]) == "ok") & np.isfinite(s) & (s > 0)
    return g, np.where(measured, s, np.inf)


def apply(sol, checks, prior, g, s_image, msgs) -> None:
    """Per frame with a fix whose focal stayed fixed (not freed by a repair): add the focal's
    contribution to ``sol["sigma"]`` / ``sol["cov"]`` (position block), set an ``ok`` frame the
    image does not confirm to ``unverified`` with the reason; fields ``focal_prior_px`` and
    ``focal_image_sigma_px`` in ``checks``. One line for the recording in ``msgs``."""
    f, sp = prior["focal_px"], prior["sigma_px"]
    n_unv = n_conf = 0
    for k, fields in enumerate(checks):
        status = sol["status"][k]
        if status not in ("ok", "untestable", "inconsistent") or "focal" in (fields.get("rejected_priors") or []):
            continue
        si = float(s_image[k])
        sf = 1.0 / np.sqrt(1.0 / sp**2 + (0.0 if not np.isfinite(si) else 1.0 / si**2))
        gk = g[k]
        fields.update(focal_prior_px=sp, focal_image_sigma_px=si if np.isfinite(si) else None)
        bounded = bool(np.all(np.isfinite(gk)))
        if bounded:
            add = np.outer(gk, gk) * sf**2
            sol["sigma"][k] = np.sqrt(np.asarray(sol["sigma"][k]) ** 2 + np.diag(add))
            if sol.get("cov") is not None:
                sol["cov"][k, 3:6, 3:6] = sol["cov"][k, 3:6, 3:6] + add
        confirmed = si <= CONFIRM_FRACTION * sp
        n_conf += confirmed
        if status != "ok" or confirmed:
            continue
        n_unv += 1
        sol["status"][k] = "unverified"
        meas = "does not measure it" if not np.isfinite(si) else f"measures it only to +- {si:.0f} px ({100 * si / f:.0f} %)"
        has_sigma = bool(np.all(np.isfinite(sol["sigma"][k])))
        effect = (
            f"the position moves {f * float(np.linalg.norm(gk)):.3g} cm per 1 % of focal; "
            + (f"sigma includes a {100 * sp / f:.2g} % focal prior" if has_sigma else "this method reports no sigma")
            if bounded
            else "its effect on the position cannot be bounded (the solve at a nearby focal failed)"
        )
        reason = (
            f"focal length untested: {f:g} px (--focal-px) is not confirmed ({prior['why']}) and this frame's "
            f"image {meas} (a near-level camera sees only f / depth): {effect}"
        )
        fields["status_reason"] = f"{reason}; {fields['status_reason']}" if fields.get("status_reason") else reason
    if n_unv or n_conf:
        msgs.append(
            f"focal length {f:g} px (--focal-px) is untested by the recording ({prior['why']}): "
            f"{n_conf} frame(s) measure it in the image (checked), {n_unv} frame(s) do not and are 'unverified'; "
            f"the reported sigma includes the focal's contribution at a {100 * sp / f:.2g} % prior"
        )

"""The per-frame path's rolling-shutter model: LED centres moved to their frame's start from the
neighbouring fixes (:mod:`occjax.geometry.frame_start`), and the test of whether the recording
supports it.

A per-frame solve treats a frame as one instant. With a rolling shutter each LED is exposed at
its own read-out time; the per-frame fixes of the neighbouring frames give the camera's motion
between them, :func:`occjax.geometry.frame_start.frame_start_points` moves each measured centre to
the image of the LED centre at the frame start and returns the move's covariance. As in the
recording model (``motion="auto"``), both models are fitted and the likelier kept: the frames
solved as instants (the fixes as they are) and the frames solved from the moved centres. A static
camera's neighbours agree within their sigma, the move is a fraction of a pixel with a covariance
of its own size and the instants stay likelier or equal; a camera that moves during the read-out
leaves a skew the instant cannot fit.
"""

from __future__ import annotations

import dataclasses

import numpy as np

FRAME_START_PASSES = 2
"""Shifts computed by :func:`frame_start_model`: from the checked fixes, then from those fixes
solved again (the same LEDs and priors) from the moved centres, whose poses no longer carry the
motion's skew (a fixed-point iteration; one pass left half of the skew's bias on paper-walk)."""

MAX_SOURCE_ROUNDS = 6
"""Rounds of :func:`frame_start_model`'s motion sources (each keeps the fixes that passed with the
motion of the round before; the sources only shrink, most recordings settle in 2-3)."""

HAS_POSE = ("ok", "inconsistent", "untestable", "unverified")
"""Checked fixes whose pose may give the first pass its motion (a moving camera's instants fail
their check: the skew); the final motion comes only from fixes that pass theirs."""


@dataclasses.dataclass
class FrameStart:
    """points (F, N, 2) px moved to the frame start; cov (F, N, 2, 2) px^2 the centre covariances
    with the move's added; moved (F,) bool the frame's motion came from a neighbour or a gyroscope;
    shift (F, N, 2) px; motion_unknown (F,) bool: the frame's centres carry the unknown-motion
    covariance (:func:`unknown_motion_cov`: no neighbour gave its motion); m2ll_static / m2ll_moved: -2 log-likelihood (LED centres and priors, with
    their normalisation) summed over the ``n_compared`` frames solved in both models with the same
    LEDs; preferred: some frame moved and the moved model is the likelier."""

    points: np.ndarray
    cov: np.ndarray
    moved: np.ndarray
    shift: np.ndarray
    motion_unknown: np.ndarray
    m2ll_static: float
    m2ll_moved: float
    n_compared: int

    @property
    def preferred(self) -> bool:
        return self.n_compared > 0 and bool(self.moved.any()) and self.m2ll_moved < self.m2ll_static

    def note(self, used: bool, gyro: bool) -> str:
        n = np.linalg.norm(self.shift, axis=-1)
        n = n[np.any(self.shift != 0, -1)]
        size = f"median {np.median(n):.3g} px, max {np.max(n):.3g} px" if n.size else "no shift"
        src = "the neighbouring fixes" + (" and the gyroscope" if gyro else "")
        ll = f"-2 log L {self.m2ll_moved:.1f} vs {self.m2ll_static:.1f} as instants over {self.n_compared} frames"
        if used:
            return (
                f"per frame: LED centres moved to the frame start (the rolling-shutter motion from {src} in "
                f"{int(self.moved.sum())} of {len(self.moved)} frames, the disc outlines; {size}; {ll})"
            )
        return f"per frame: frames solved as instants (the rolling-shutter motion from {src} is not likelier: {ll})"


def led_radii(rec, ids, shape) -> np.ndarray:
    """(F, N) m disc radius of each LED slot of :func:`occjax.locate.frames_to_arrays` (0: no
    ``diameter_m`` in the map)."""
    diam = {led["id"]: led.get("diameter_m") for led in rec.leds}
    radius = np.zeros(shape)
    for k, keys in enumerate(ids):
        radius[k, : len(keys)] = [0.5 * (diam.get(i) or 0.0) for i in keys]
    return radius


def _m2ll(check, mask):
    """(F,) -2 log-likelihood of each checked fix: its LEDs' and priors' Gaussian log-densities."""
    return -2.0 * (np.sum(np.where(mask, check.led_loglik, 0.0), 1) + check.prior_loglik)


def frame_start_model(
    rec, idx, pts, world, mask, ids, intr, fixes, cov, imu_rp, imu_sigma, *, focal_prior=None, static_points=None
):
    """Each LED centre moved from its outline centre at its own read-out time to the LED centre's
    image at the frame start, with the motion from the neighbouring frames' fixes (or the
    gyroscope), and both models' likelihoods (:class:`FrameStart`).

    rec: the recording (``row_time_s``, ``readout_axis``, ``exposure_s``, frame times, gyroscope,
    the map's ``diameter_m``); pts (F, N, 2) px measured centres, world (F, N, 3), mask (F, N),
    ids per frame; intr: :class:`occjax.locate.CameraSetup`; fixes: the joint arrays of
    :func:`occjax.locate.solve_frames` after the model check (``kept``: the LEDs, map positions
    and IMU each fix uses, a repaired fix its repair); cov (F, N, 2, 2) px^2 the centre
    covariances; imu_rp (F, 2), imu_sigma (F,) rad (inf: none); focal_prior (mean, sigma) px or None;
    static_points: the centres the instants were solved from (default ``pts``; through a lens, the
    outline-corrected ones, :func:`outline_centres`: the moves here contain that correction)."""
    from occjax.geometry.check import check_solutions, observations
    from occjax.geometry.frame_start import frame_start_points
    from occjax.locate import frame_times, gyro_for, solve_frames

    F = len(idx)
    t_s, t_source = frame_times(rec, idx)
    row_time = rec.row_time_s if t_source != "frame index" else None  # no frame clock: no motion
    radius = led_radii(rec, ids, mask.shape)
    lens = intr.lens if any(intr.distortion) else None
    kept = fixes.get("kept") or {"mask": mask, "world": world, "imu_sigma": np.asarray(imu_sigma, float)}
    k_mask, k_sigma = kept["mask"], kept["imu_sigma"]
    k_world = np.where(k_mask[..., None], kept["world"], world)  # a repaired fix's map, e.g. a swap undone
    estimate_focal = intr.focal_px is None
    gyro = gyro_for(rec, idx)

    def checked(P, c, s):
        o = observations(P, k_world, k_mask, c, imu_rp, k_sigma, None if estimate_focal else focal_prior)
        chk, _ = check_solutions(
            s["position"], s["rvec"], s["focal"], s["cx"], s["cy"], o, estimate_focal, distortion=intr.lens
        )
        return chk

    usable = np.isin(np.asarray(fixes["status"], dtype=object), HAS_POSE)
    cov0 = fixes["cov"][:, :6, :6] if fixes.get("cov") is not None else np.zeros((F, 6, 6))
    static_ll = _m2ll(checked(pts if static_points is None else static_points, cov, fixes), k_mask)
    static_ok = usable & np.isfinite(static_ll)

    def passes(usable):
        """FRAME_START_PASSES moves from the checked fixes ``usable``; returns the last pass and the
        fixes that passed every pass's check with their own motion known (the motion sources
        thereafter)."""
        moved_fix, cov_pose = fixes, cov0
        for _ in range(FRAME_START_PASSES):
            P, extra, moved, shift = frame_start_points(
                pts, k_world, mask, radius, moved_fix["rvec"], moved_fix["position"], cov_pose, usable, t_s,
                moved_fix["focal"], moved_fix["cx"], moved_fix["cy"], lens, rec.readout_axis, row_time,
                rec.exposure_s, gyro,
            )  # fmt: skip
            unknown = unknown_motion_cov(pts, mask, moved, shift, rec.readout_axis, row_time, rec.exposure_s)
            extra = extra + unknown
            # the kept LEDs and priors of each checked fix, solved again from the moved centres; only
            # a fix that passes its check there, at centres that do not carry the unknown-motion
            # spread (under which the image tests nothing), gives its neighbours their motion
            moved_fix = solve_frames(P, k_world, k_mask, intr, imu_rp, k_sigma, "joint", cov + extra)
            chk = checked(P, cov + extra, moved_fix)
            usable = usable & (np.asarray(moved_fix["status"], dtype=object) == "ok") & np.asarray(chk.passed, bool)
            usable = usable & ~_carries(unknown, mask)
            cov_pose = moved_fix["cov"][:, :6, :6]
            if row_time is None:
                break
        return P, extra, moved, shift, moved_fix, _m2ll(chk, k_mask), usable, unknown

    # the motion sources: the checked fixes (a moving camera's instants fail their check: the
    # skew), then, until none changes, only the fixes that passed their check at the centres moved
    # with the motion of the sources before (a fix that fails never gives a neighbour its motion,
    # nor the unknown-motion spread its second moment: the first sources' shifts, from failing
    # instants, can be hundreds of px with a covariance under which anything passes)
    sources = usable
    for _ in range(MAX_SOURCE_ROUNDS):
        P, extra, moved, shift, moved_fix, moved_ll, passed, unknown = passes(sources)
        if row_time is None or np.array_equal(passed, sources):
            break
        sources = passed
    both = static_ok & np.isfinite(moved_ll) & (np.asarray(moved_fix["status"], dtype=object) == "ok")
    unknown_frames = _carries(unknown, mask)
    return FrameStart(
        P, cov + extra, moved, shift, unknown_frames,
        float(static_ll[both].sum()), float(moved_ll[both].sum()), int(both.sum()),
    )  # fmt: skip


def _carries(unknown, mask) -> np.ndarray:
    """(F,) bool: the frame's LED centres carry the unknown-motion covariance."""
    return np.any(mask & np.any(unknown != 0, axis=(-2, -1)), axis=1)


def unknown_motion_cov(pts, mask, moved, shift, readout_axis, row_time_s, exposure_s):
    """(F, N, 2, 2) px^2: the uncertainty of a frame whose motion no neighbour gives (``moved``
    False) in a recording whose other frames move: its LEDs are imaged ``tau`` after the frame start
    with an unknown image velocity, of the second moment the moved frames show,
    ``A = sum(shift shift^T) / sum(tau^2)`` over their LEDs, so ``cov = tau^2 A``. 0 where every
    frame moved, none did, or without a read-out time."""
    from occjax.geometry.rolling_shutter import led_times

    out = np.zeros(mask.shape + (2, 2))
    if row_time_s is None:
        return out
    tau = led_times(np.asarray(pts, float), readout_axis, row_time_s, exposure_s)
    src = mask & moved[:, None]
    lost = mask & ~moved[:, None]
    if not src.any() or not lost.any():
        return out
    d = shift[src]
    A = np.einsum("ka,kb->ab", d, d) / max(float(np.sum(tau[src] ** 2)), 1e-30)
    out[lost] = tau[lost][:, None, None] ** 2 * A
    return out


def has_outline_offset(rec, ids, mask, intr) -> bool:
    """Whether the per-frame path corrects the centres for the disc outline: LEDs with a
    ``diameter_m`` in the map (the outline of a disc seen obliquely, or through a lens, is not
    centred on the image of its centre: 0.17 px median, 0.68 px max on the calibration scenario's
    tilted frames, against 0.03 px centre noise)."""
    del intr  # the lens enters the correction, not the decision
    return bool(np.any(led_radii(rec, ids, mask.shape)[mask] > 0))


def outline_centres(rec, ids, pts, world, mask, intr, fixes):
    """Measured centres (F, N, 2) px corrected from the centre of each disc's image outline (through
    the lens where there is one: :func:`occjax.geometry.rolling_shutter.outline_centre_px`, the
    model the recording model and the calibration bundle use) to the image of the LED centre, at
    each frame's checked
    fix (``fixes`` as for :func:`frame_start_model`; a frame without a pose keeps its centres).
    Returns (centres, (median, max) |correction| px)."""
    from occjax.geometry.frame_start import frame_start_points

    F = len(ids)
    kept = fixes.get("kept") or {"mask": mask, "world": world}
    k_world = np.where(kept["mask"][..., None], kept["world"], world)
    usable = np.isin(np.asarray(fixes["status"], dtype=object), HAS_POSE)
    P, _, _, shift = frame_start_points(
        pts, k_world, mask, led_radii(rec, ids, mask.shape), fixes["rvec"], fixes["position"], np.zeros((F, 6, 6)),
        usable, np.arange(F, dtype=float), fixes["focal"], fixes["cx"], fixes["cy"], intr.lens,
    )  # fmt: skip
    n = np.linalg.norm(shift, axis=-1)[mask & usable[:, None]]
    return P, (float(np.median(n)), float(np.max(n))) if n.size else (0.0, 0.0)

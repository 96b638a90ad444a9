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
    LEDs; preferred: some frame moved and the moved model is the likelier; sources (F,) bool the
    fixes that gave the final shifts their motion, t_s (F,) s the frame times, gyro_on (F,) bool a
    gyroscope gave the frame's rotation (:func:`motion_tested`); tracks: the moved frames' shifts
    against the LEDs' image tracks (:func:`track_test`; None: no read-out time)."""

    points: np.ndarray
    cov: np.ndarray
    moved: np.ndarray
    shift: np.ndarray
    motion_unknown: np.ndarray
    m2ll_static: float
    m2ll_moved: float
    n_compared: int
    sources: np.ndarray | None = None
    t_s: np.ndarray | None = None
    gyro_on: np.ndarray | None = None
    tracks: TrackTest | None = None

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
            gave = usable  # the motion sources of this pass's shifts
            P, extra, moved, shift, pose_part = frame_start_points(
                pts, k_world, mask, radius, moved_fix["rvec"], moved_fix["position"], cov_pose, usable, t_s,
                moved_fix["focal"], moved_fix["cx"], moved_fix["cy"], lens, rec.readout_axis, row_time,
                rec.exposure_s, gyro, return_pose_cov=True,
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
        return P, extra, moved, shift, moved_fix, _m2ll(chk, k_mask), usable, unknown, gave, pose_part

    # the motion sources: the checked fixes (a moving camera's instants fail their check: the
    # skew), then, until none changes, only the fixes that passed their check at the centres moved
    # with the motion of the sources before (a fix that fails never gives a neighbour its motion,
    # nor the unknown-motion spread its second moment: the first sources' shifts, from failing
    # instants, can be hundreds of px with a covariance under which anything passes)
    sources = usable
    for _ in range(MAX_SOURCE_ROUNDS):
        P, extra, moved, shift, moved_fix, moved_ll, passed, unknown, gave, pose_part = passes(sources)
        if row_time is None or np.array_equal(passed, sources):
            break
        sources = passed
    both = static_ok & np.isfinite(moved_ll) & (np.asarray(moved_fix["status"], dtype=object) == "ok")
    unknown_frames = _carries(unknown, mask)
    gyro_on = np.zeros(F, bool) if gyro is None else np.all(np.isfinite(gyro), 1)
    tracks = None
    if row_time is not None and F > 1:
        from occjax.geometry.frame_start import default_gap_s
        from occjax.geometry.rolling_shutter import led_times

        tau = led_times(np.asarray(pts, float), rec.readout_axis, row_time, rec.exposure_s)
        v, cov_v = image_tracks(pts, mask, ids, t_s, tau, cov, default_gap_s(t_s))
        motion_shift = np.where(mask[..., None], (pts if static_points is None else static_points) - P, 0.0)
        tracks = track_test(motion_shift, tau, cov + pose_part, v, cov_v, mask & moved[:, None])
    return FrameStart(
        P, cov + extra, moved, shift, unknown_frames,
        float(static_ll[both].sum()), float(moved_ll[both].sum()), int(both.sum()),
        np.asarray(gave, bool) & (row_time is not None), t_s, gyro_on, tracks,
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


MIN_VELOCITY_CHANGES = 12
"""Two-sided motion frames needed to estimate the recording's velocity-change covariance
(:func:`motion_tested`: 6 x 6, 2 samples per dimension); with fewer, no frame's motion is tested."""

MAX_TRIM_ROUNDS = 10
MAX_REFERENCE_INTERVALS = 5.0
"""An isolated pair's velocity is compared with a tested one at most this many median frame
intervals away (interval midpoints; 2 x the frame-start model's GAP_FRAMES); farther, the
allowance ``m^2 Q`` would exceed any velocity a walking camera has and test nothing."""


@dataclasses.dataclass
class MotionTest:
    """Whether each frame's rolling-shutter motion is tested (:func:`motion_tested`). tested (F,)
    bool; chi2 (F,), dof (F,) int, p_value (F,): the velocity-change test of a frame with a source
    on both sides (NaN / 0 elsewhere); partner (F,) int: the frame whose two-sided test covers a
    one-sided frame's velocity (-1: none, the frame itself where it has two sides); reason (F,)
    object: why a moved frame's motion is untested (None: tested, or not moved); Q (6, 6) the
    recording's velocity-change covariance ([rad/s, m/s]^2; None: too few two-sided frames);
    n_two_sided: the frames it was estimated from (before trimming)."""

    tested: np.ndarray
    chi2: np.ndarray
    dof: np.ndarray
    p_value: np.ndarray
    partner: np.ndarray
    reason: np.ndarray
    Q: np.ndarray | None
    n_two_sided: int


def velocity_change_cov(d, cov, alpha):
    """The recording's velocity-change covariance Q (K, K) from K-vectors ``d`` (n, K) with
    measurement covariances ``cov`` (n, K, K): ``mean(d d^T - cov)`` (method of moments, clipped to
    positive semi-definite) over the samples that pass ``d^T (cov + Q)^-1 d`` at ``alpha``,
    re-estimated until the set is stable (starting from all). Returns (Q, inliers (n,) bool)."""
    from occjax.geometry.check import chi2_sf

    inl = np.ones(len(d), bool)
    for _ in range(MAX_TRIM_ROUNDS):
        Q = np.mean(d[inl, :, None] * d[inl, None, :] - cov[inl], 0)
        ev, U = np.linalg.eigh(0.5 * (Q + Q.T))
        Q = (U * np.clip(ev, 0.0, None)) @ U.T
        x2 = np.einsum("na,na->n", d, np.linalg.solve(cov + Q, d[..., None])[..., 0])
        new = np.asarray(chi2_sf(x2, d.shape[1])) >= alpha
        if np.array_equal(new, inl) or new.sum() < MIN_VELOCITY_CHANGES:
            break
        inl = new
    return Q, inl


def _velocity(R, C, S, t, a, b):
    """Velocity (6,) [rad/s camera axes, m/s] from fix a to fix b and its covariance (6, 6)."""
    from occjax.geometry.rotation import so3_log_np

    dt = t[b] - t[a]
    u = np.concatenate([so3_log_np(R[b] @ R[a].T), C[b] - C[a]]) / dt
    return u, (S[a] + S[b]) / dt**2


def motion_tested(fs: FrameStart, rvec, position, cov_pose, alpha=None, max_gap_s=None) -> MotionTest:
    """Which frames' rolling-shutter motion the recording tests.

    A frame's motion is a velocity from the fixes of its motion sources (:class:`FrameStart`
    ``sources``); its uncertainty in the moved centres is the velocity's change across the frame,
    estimated from the two sides' difference, or the whole shift where there is one side only
    (:func:`occjax.geometry.frame_start.frame_start_points`). That covariance grows with the shift
    itself, so a wrong motion carries the spread under which it passes: neighbouring fixes, each
    the other's motion source, can move each other's centres by hundreds of px and all pass (a
    3-LED walk with the IMU in degrees: 0.5-2 m off as ``ok``). What tests a velocity is a second
    one, against the velocity changes the recording shows. For a frame i with sources a < i < b on
    both sides, ``d = v(i -> b) - v(a -> i)`` (rotation ``log(R_b R_i^T) / dt_f - log(R_i R_a^T) /
    dt_b`` rad/s, camera axes, and position m/s) has covariance ``C_d = S_b / dt_f^2 + S_a / dt_b^2
    + S_i (1/dt_f + 1/dt_b)^2`` from the three fixes' pose covariances ``cov_pose`` (F, 6, 6)
    (first order: inter-frame rotations are small) plus the camera's own velocity change ``Q``,
    estimated over the recording's two-sided frames (:func:`velocity_change_cov`: outliers
    trimmed, so one wild pair cannot certify itself; at least :data:`MIN_VELOCITY_CHANGES`, else
    nothing is tested). ``d^T (C_d + Q)^-1 d ~ chi-square(6)`` (3, position only, where a gyroscope
    gives the rotation); the frame's motion is tested when ``p >= alpha`` (default
    :data:`occjax.geometry.check.ALPHA`). A one-sided frame (the first or last of a run of
    sources) uses the velocity between it and its one source b, which is b's backward or forward
    velocity: tested when b has two sides and passes. A frame whose only partner has one side too
    (an isolated pair: each the other's only source) is tested against the nearest velocity that a
    passed two-sided test covers, ``m`` median frame intervals away (at most
    :data:`MAX_REFERENCE_INTERVALS`), with
    ``m^2 Q`` for the velocity change over that time (a constant acceleration); without one its
    velocity is untested.

    rvec (F, 3) world->camera, position (F, 3) m: the frames' final fixes (NaN: none). Returns
    :class:`MotionTest`."""
    from occjax.geometry.check import ALPHA, chi2_sf
    from occjax.geometry.frame_start import default_gap_s, motion_partners
    from occjax.geometry.rotation import so3_exp_np, so3_log_np

    alpha = ALPHA if alpha is None else alpha
    t = np.asarray(fs.t_s, float)
    F = t.size
    i = np.arange(F)
    rvec = np.asarray(rvec, float)
    R = so3_exp_np(np.nan_to_num(rvec))
    C = np.asarray(position, float)
    S = np.asarray(cov_pose, float)[:, :6, :6]
    finite = np.all(np.isfinite(C), 1) & np.all(np.isfinite(rvec), 1) & np.all(np.isfinite(S), (1, 2))
    src = np.asarray(fs.sources, bool)
    gyro_on = np.zeros(F, bool) if fs.gyro_on is None else np.asarray(fs.gyro_on, bool)
    gap = default_gap_s(t) if max_gap_s is None else max_gap_s
    p1, n1, p2, n2 = motion_partners(t, src, gap)
    two = (n1 > i) & (p2 < i)
    chi2, dof, pv = np.full(F, np.nan), np.zeros(F, int), np.full(F, np.nan)
    ks = np.flatnonzero(two & finite & finite[p2] & finite[n1])
    a, b = p2[ks], n1[ks]
    dtb, dtf = (t[ks] - t[a])[:, None], (t[b] - t[ks])[:, None]
    w = so3_log_np(R[b] @ np.swapaxes(R[ks], -1, -2)) / dtf - so3_log_np(R[ks] @ np.swapaxes(R[a], -1, -2)) / dtb
    v = (C[b] - C[ks]) / dtf - (C[ks] - C[a]) / dtb
    d = np.concatenate([w, v], 1)  # (n, 6)
    cov = S[b] / dtf[..., None] ** 2 + S[a] / dtb[..., None] ** 2 + S[ks] * ((1 / dtf + 1 / dtb) ** 2)[..., None]
    Q = None
    if ks.size >= MIN_VELOCITY_CHANGES:
        Q, _ = velocity_change_cov(d, cov, alpha)
        for j, k in enumerate(ks):
            keep = slice(3, 6) if gyro_on[k] else slice(0, 6)
            dk, ck = d[j, keep], (cov[j] + Q)[keep, keep]
            try:
                chi2[k] = float(dk @ np.linalg.solve(ck, dk))
            except np.linalg.LinAlgError:
                continue
            dof[k] = dk.size
            pv[k] = float(chi2_sf(chi2[k], dof[k]))
    passed = two & (pv >= alpha)
    one = (p1 != n1) & ~two
    other = np.where(n1 != i, n1, p1)
    partner = np.where(two, i, np.where(one, other, -1))
    tested = passed | (one & passed[other] & two[other])
    # an isolated pair (each the other's only source): its one velocity against the nearest velocity
    # a passed two-sided test covers, m median frame intervals away, with m^2 Q for the velocity
    # change over that time (a constant acceleration; the two-sided test's m is 1)
    if Q is not None:
        dt0 = float(np.median(np.diff(t)))
        ref = {}  # interval (a, b) -> its velocity (6,) and covariance (6, 6)
        for k in np.flatnonzero(passed):
            for x, y in ((p2[k], k), (k, n1[k])):
                ref[(int(x), int(y))] = _velocity(R, C, S, t, x, y)
        mids = np.array([0.5 * (t[x] + t[y]) for x, y in ref]) if ref else np.zeros(0)
        vals = list(ref.values())
        for k in np.flatnonzero(one & ~two[other] & finite & finite[other]):
            lo, hi = sorted((int(k), int(other[k])))
            if (lo, hi) in ref or not mids.size:
                continue
            m = np.round(np.abs(mids - 0.5 * (t[lo] + t[hi])) / dt0, 6)
            j = int(np.argmin(m))
            if m[j] > MAX_REFERENCE_INTERVALS:
                continue
            u, Cu = _velocity(R, C, S, t, lo, hi)
            keep = slice(3, 6) if gyro_on[k] else slice(0, 6)
            dk = (u - vals[j][0])[keep]
            ck = (Cu + vals[j][1] + m[j] ** 2 * Q)[keep, keep]
            chi2[k] = float(dk @ np.linalg.solve(ck, dk))
            dof[k] = dk.size
            pv[k] = float(chi2_sf(chi2[k], dof[k]))
            tested[k] = pv[k] >= alpha
            partner[k] = -2 if not tested[k] else partner[k]
    moved = np.asarray(fs.moved, bool) & ~np.asarray(fs.motion_unknown, bool)
    reason = np.full(F, None, dtype=object)
    for k in np.flatnonzero(moved & (two | one) & ~tested):  # a gyroscope's rotation alone: not this test
        if Q is None:
            reason[k] = (
                f"motion untested: {ks.size} frame(s) have motion sources on both sides (fewer than "
                f"{MIN_VELOCITY_CHANGES}): too few to know the camera's velocity changes, so nothing tests "
                "the rolling-shutter motion its neighbouring fixes give it"
            )
        elif two[k] and np.isfinite(pv[k]):
            reason[k] = (
                f"motion untested: the velocities from the fixes before and after this frame disagree beyond "
                f"the recording's velocity changes (chi2 {chi2[k]:.3g} for {dof[k]} dof, p {pv[k]:.2g})"
            )
        elif two[k]:
            reason[k] = "motion untested: the neighbouring fixes' velocities could not be compared"
        elif one[k] and two[other[k]]:
            reason[k] = (
                f"motion untested: its rolling-shutter motion is the velocity to frame {int(other[k])}, "
                f"whose velocities before and after disagree (p {pv[other[k]]:.2g})"
            )
        elif np.isfinite(pv[k]):
            reason[k] = (
                f"motion untested: its rolling-shutter motion is the velocity to frame {int(other[k])} alone (each "
                f"the other's only source), and it disagrees with the nearest tested velocity beyond the "
                f"recording's velocity changes (chi2 {chi2[k]:.3g} for {dof[k]} dof, p {pv[k]:.2g})"
            )
        else:
            reason[k] = (
                "motion untested: its rolling-shutter motion comes from one neighbouring fix whose own "
                "motion has no second side, and no tested velocity is near; nothing tests it (each may be "
                "the other's only source)"
            )
    return MotionTest(tested, chi2, dof, pv, partner, reason, Q, int(ks.size))



@dataclasses.dataclass
class TrackTest:
    """The motion shifts of :func:`frame_start_model` against the LEDs' own image tracks
    (:func:`track_test`). chi2 (F,), dof (F,) int (0: no LED of the frame has a track), p_value (F,)
    (NaN: untested); velocity (F, N, 2) px/s the tracks' image velocities (NaN: no track)."""

    chi2: np.ndarray
    dof: np.ndarray
    p_value: np.ndarray
    velocity: np.ndarray

    def contradicted(self, alpha=None) -> np.ndarray:
        """(F,) bool: the frame's motion shifts contradict its tracks at ``alpha``."""
        from occjax.geometry.check import ALPHA

        a = ALPHA if alpha is None else alpha
        return (self.dof > 0) & (np.nan_to_num(self.p_value, nan=1.0) < a)


def image_tracks(pts, mask, ids, t_s, tau, cov, max_gap_s):
    """Image velocity of each LED from its own measured centres in the neighbouring frames.

    pts (F, N, 2) px measured centres, mask (F, N), ids per frame (slot order), t_s (F,) frame
    starts s, tau (F, N) s each centre's time after its frame's start, cov (F, N, 2, 2) px^2 the
    centre covariances; a neighbour is the frame before / after within ``max_gap_s`` that decoded
    the same ID. Between the centres' own times ``T = t + tau``: two sides
    ``v = (u_n - u_p) / (T_n - T_p)``, with the change across the frame
    ``dv = (u_n - u_i) / (T_n - T_i) - (u_i - u_p) / (T_i - T_p)`` (the image's acceleration over a
    frame interval); one side the one difference, its change unknown (taken as ``|v|``).
    Returns (v (F, N, 2) px/s, NaN: no neighbour; cov_v (F, N, 2, 2) (px/s)^2: the velocity's
    noise from the centres' plus ``2 |dv|^2`` in every direction: the constant-velocity errors of
    this velocity and of the model it tests are each at most that change, whose direction turns
    within a frame interval (a swaying camera's image reverses within one)."""
    pts = np.asarray(pts, float)
    F, N = mask.shape
    key = np.full((F, N), -1, np.int64)
    for k, keys in enumerate(ids):  # F list reads, no numerics
        key[k, : len(keys)] = [int(x) if x is not None else -1 for x in keys]
    key = np.where(mask, key, -1)
    T = np.asarray(t_s, float)[:, None] + np.asarray(tau, float)

    def side(step):
        """(F, N) bool has the neighbour, its centres, times and covariances."""
        j = np.clip(np.arange(F) + step, 0, F - 1)
        near = (np.arange(F) + step >= 0) & (np.arange(F) + step < F)
        near &= np.abs(np.asarray(t_s, float)[j] - np.asarray(t_s, float)) <= max_gap_s
        same = (key[:, :, None] == key[j][:, None, :]) & (key[:, :, None] >= 0)  # (F, N, N)
        has = same.any(-1) & near[:, None]
        slot = np.argmax(same, -1)
        take = lambda a: np.take_along_axis(a[j], slot.reshape((F, N) + (1,) * (a.ndim - 2)), 1)
        return has, take(pts), take(T), take(np.asarray(cov, float))

    hp, up, Tp, Sp = side(-1)
    hn, un, Tn, Sn = side(+1)
    with np.errstate(divide="ignore", invalid="ignore"):
        vb = (pts - up) / (T - Tp)[..., None]
        vf = (un - pts) / (Tn - T)[..., None]
        v2 = (un - up) / (Tn - Tp)[..., None]
        cov2 = (Sn + Sp) / ((Tn - Tp) ** 2)[..., None, None]
    two = hp & hn
    S = np.asarray(cov, float)
    dv = vf - vb
    cov2 = cov2 + 2.0 * np.sum(dv**2, -1)[..., None, None] * np.eye(2)
    v1 = np.where(hn[..., None], vf, vb)
    dt1 = np.where(hn, Tn - T, np.where(hp, T - Tp, 1.0))
    cov1 = (np.where(hn[..., None, None], Sn, Sp) + S) / (dt1**2)[..., None, None]
    cov1 = cov1 + 2.0 * np.sum(v1**2, -1)[..., None, None] * np.eye(2)
    one = (hp | hn) & ~two
    v = np.where(two[..., None], v2, np.where(one[..., None], v1, np.nan))
    cv = np.where(two[..., None, None], cov2, np.where(one[..., None, None], cov1, np.nan))
    return v, cv


def track_test(motion_shift, tau, cov, v, cov_v, mask) -> TrackTest:
    """The motion shifts ``motion_shift`` (F, N, 2) px (a centre's image at its own time ``tau``
    (F, N) s minus the image at its frame's start, from the neighbouring fixes) against the tracks'
    ``tau v`` (:func:`image_tracks`): ``e = shift - tau v``, ``e^T (tau^2 cov_v + cov)^-1 e`` summed
    over the frame's tracked LEDs ~ chi-square(2 n). Independent of the fixes, whose own
    covariance grows with a wrong motion (a wrong ID's fixes jumping metres between frames moved
    the centres by 634 px, certified by a move covariance of the same size, while the LEDs' image
    tracks moved 5 px a frame). cov (F, N, 2, 2) px^2: the centres' covariances (a floor)."""
    from occjax.geometry.check import chi2_sf

    tau = np.asarray(tau, float)
    on = mask & np.all(np.isfinite(v), -1)
    e = np.where(on[..., None], np.asarray(motion_shift, float) - tau[..., None] * np.nan_to_num(v), 0.0)
    C = tau[..., None, None] ** 2 * np.nan_to_num(cov_v) + np.asarray(cov, float)
    C = np.where(on[..., None, None], C, np.eye(2))
    q = np.einsum("fna,fna->fn", e, np.linalg.solve(C, e[..., None])[..., 0])
    chi2 = np.sum(np.where(on, q, 0.0), 1)
    dof = 2 * on.sum(1)
    p = np.where(dof > 0, np.asarray(chi2_sf(chi2, np.maximum(dof, 1)), float), np.nan)
    return TrackTest(chi2, dof, p, v)

"""Decode + solve a recording frame by frame: the pipeline behind ``occjax locate`` and ``fit``.

Per frame, the decoded LEDs with an ID in the LED map give image points (N, 2) and world points
(N, 3); frames are solved together with ``jit(vmap)`` in fixed-size chunks whose LED axis is padded
to a bucket size (4, 8, 16, ...), so recordings of any length and LED count reuse a handful of
compiled shapes. Intrinsics come from ``--focal-px``, a calibration file, or the recording's
``camera`` block, in that order; without a focal length the joint method estimates it per frame.
"""

from __future__ import annotations

import dataclasses
import json
import time
import warnings

import numpy as np

from occjax.focal_check import untested_focal
from occjax.geometry.camera import distortion_coefficients
from occjax.geometry.padding import pad_axis0, stack_by_id
from occjax.geometry.status import Status, status_name
from occjax.locate_settings import DEFAULT_PIXEL_SIGMA, LocateSettings
from occjax.model_check import NO_CHECK, check_and_repair, decoder_alternatives, focal_conflict

CHUNK_FRAMES = 64
DEFAULT_IMU_SIGMA_RAD = np.deg2rad(0.5)


@dataclasses.dataclass
class CameraSetup:
    """The camera a recording is solved with, and where each part came from."""

    focal_px: float | None  # None: estimate
    cx: float
    cy: float
    source: str
    focal_prior: tuple[float, float] | None = None
    distortion: tuple = (0.0,) * 5  # OpenCV (k1, k2, p1, p2, k3), known
    distortion_source: str | None = None

    @property
    def lens(self):
        """The distortion as a :class:`occjax.geometry.camera.AbstractDistortion`."""
        from occjax.geometry.camera import distortion_from_coefficients

        return distortion_from_coefficients(self.distortion)

    def camera(self, focal_px=None):
        """A :class:`occjax.geometry.camera.Camera` (focal: the known one, or ``focal_px``)."""
        from occjax.geometry.camera import pinhole

        return pinhole(self.focal_px if focal_px is None else focal_px, self.cx, self.cy, distortion=self.lens)

    def as_dict(self) -> dict:
        d = {k: getattr(self, k) for k in ("focal_px", "cx", "cy", "source", "focal_prior")}
        if any(self.distortion):
            d.update(distortion=list(self.distortion), distortion_source=self.distortion_source)
        return d


def resolve_intrinsics(rec, focal_px=None, calibration=None, estimate_focal=False) -> CameraSetup:
    """Focal length, principal point and lens distortion for a recording, and where they came from.

    Focal: ``--focal-px``, a calibration file, the recording's ``camera.fx`` (unless estimated).
    Distortion: a calibration file's k1, k2, p1, p2, k3 when it has any, else the recording's
    ``camera`` block; every solver models it, whether or not the focal length is known."""
    cx = rec.camera.get("cx")
    cy = rec.camera.get("cy")
    cx = (rec.width - 1) / 2.0 if cx is None else cx
    cy = (rec.height - 1) / 2.0 if cy is None else cy
    dist = distortion_coefficients(rec.camera) or (0.0,) * 5
    dsrc = "recording camera block" if any(dist) else None
    if calibration is not None:
        from occjax.calibrate import load_calibration

        cal = load_calibration(calibration, width=rec.width, height=rec.height)
        cx = cal.get("cx", cx) if cal.get("cx") is not None else cx
        cy = cal.get("cy", cy) if cal.get("cy") is not None else cy
        if distortion_coefficients(cal) is not None:
            dist = distortion_coefficients(cal)
            dsrc = f"calibration {calibration}"

    def setup(f, src, prior=None):
        return CameraSetup(f, cx, cy, src, prior, dist, dsrc)

    if calibration is not None and focal_px is None:
        f = float(cal["focal_px"])
        sigma = cal.get("sigma_focal_px")
        if estimate_focal and sigma:
            return setup(None, f"calibration {calibration} (prior)", (f, float(sigma)))
        return setup(f, f"calibration {calibration}")
    if focal_px is not None:
        return setup(float(focal_px), "--focal-px")
    f = rec.camera.get("fx")
    if f is not None and not estimate_focal:
        return setup(float(f), "recording camera.fx")
    return setup(None, "estimated per frame")


class _CountingRecording:
    """Wraps a Recording so that streaming its frames reports progress."""

    def __init__(self, rec, progress):
        self._rec, self._progress = rec, progress

    def __getattr__(self, name):
        return getattr(self._rec, name)

    def iter_frames(self):
        for item in self._rec.iter_frames():
            yield item
            self._progress(1)


@dataclasses.dataclass
class LocateResult:
    frames: list[dict]  # one per frame, the fields of _frame_record (index, t_s, status, position_m, ...,
    # + the model check's "chi2", "dof", "p_value", "status_reason", "rejected_leds", "rejected_priors",
    # "sigma_scale" (occjax.model_check))
    tracks: list[dict]
    intrinsics: dict
    method: str
    timing: dict
    warnings: list[str]
    recording: dict | None = None  # the recording-level model's shared estimates (None: per-frame fixes)

    def summary(self) -> dict:
        st: dict[str, int] = {}
        for f in self.frames:
            st[f["status"]] = st.get(f["status"], 0) + 1
        err = np.array([f["error_m"] for f in self.frames if f.get("error_m") is not None], dtype=float)
        n = len(self.frames)
        total = self.timing.get("decode_s", 0.0) + self.timing.get("solve_s", 0.0)
        return {
            "method": self.method,
            "n_frames": n,
            "n_ok": st.get("ok", 0),
            "status_counts": st,
            "error_m": error_stats(err),
            "intrinsics": self.intrinsics,
            "timing": {**self.timing, "frames_per_s": n / total if total > 0 else None},
            "tracks": [
                {k: t.get(k) for k in ("track", "id", "status", "frames", "freq_hz", "confidence")} for t in self.tracks
            ],
            "warnings": self.warnings,
            "recording": self.recording,
        }

    def table_rows(self) -> list[dict]:
        """Flat rows (one per frame) for CSV output (the columns of occjax.fit.store.FRAME_COLUMNS
        but ``recording``): the frame record's vectors split into x/y/z columns, the off-diagonal
        position covariance, the rejected LED IDs and priors as lists."""
        rows = []
        for f in self.frames:
            p, s = f["position_m"] or [None] * 3, f["sigma_m"] or [None] * 3
            att, rv, tv = (f.get(k) or [None] * 3 for k in ("attitude_rad", "rvec", "tvec"))
            c = f.get("cov_position_m2")
            rows.append(
                {
                    "frame": f["index"],
                    "t_s": f.get("t_s"),
                    "status": f["status"],
                    **dict(zip(("x_m", "y_m", "z_m"), p, strict=True)),
                    "focal_px": f["focal_px"],
                    **dict(zip(("sigma_x_m", "sigma_y_m", "sigma_z_m"), s, strict=True)),
                    "cov_xy_m2": c[0][1] if c else None,
                    "cov_xz_m2": c[0][2] if c else None,
                    "cov_yz_m2": c[1][2] if c else None,
                    **dict(zip(("roll_rad", "pitch_rad", "yaw_rad"), att, strict=True)),
                    **dict(zip(("rvec_x", "rvec_y", "rvec_z"), rv, strict=True)),
                    **dict(zip(("tvec_x_m", "tvec_y_m", "tvec_z_m"), tv, strict=True)),
                    "n_leds": len(f["leds"]),
                    "leds": f["leds"],
                    "rms_px": f["rms_px"],
                    "error_m": f["error_m"],
                    "chi2": f.get("chi2"),
                    "dof": f.get("dof"),
                    "p_value": f.get("p_value"),
                    "sigma_scale": f.get("sigma_scale"),
                    "status_reason": f.get("status_reason"),
                    "rejected_leds": [r["id"] for r in f.get("rejected_leds") or []],
                    "rejected_priors": list(f.get("rejected_priors") or []),
                }
            )
        return rows

    def to_json(self, **kw) -> str:
        return json.dumps({"frames": self.frames, "summary": self.summary()}, default=_json_default, **kw)


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o).__name__)


def error_stats(x) -> dict | None:
    """n, median, mean, 95th percentile and max of the finite values of ``x``; None if there are none."""
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return None
    return {
        "n": int(x.size),
        "median": float(np.median(x)),
        "mean": float(np.mean(x)),
        "p95": float(np.percentile(x, 95)),
        "max": float(np.max(x)),
    }


def frames_to_arrays(decoded_frames: list[dict], led_map: dict[int, np.ndarray]):
    """Decoded frames -> (indices (F,), points (F, N, 2), world (F, N, 3), mask (F, N), ids list).

    Only LEDs with an ID in the map are used; an ID seen twice in a frame is dropped (both).
    """
    dets = [[(led.get("id"), led["center_px"]) for led in fr["leds"]] for fr in decoded_frames]
    pts, world, mask, ids = stack_by_id(dets, led_map)
    idx = np.array([fr["index"] for fr in decoded_frames], dtype=int)
    return idx, pts, world, mask, ids


def imu_priors(rec, idx):
    """(F, 2) roll, pitch and (F,) sigma (inf where the frame has no IMU row)."""
    rp = np.zeros((len(idx), 2))
    sig = np.full(len(idx), np.inf)
    if rec.imu is None:
        return rp, sig
    lookup = {int(f): k for k, f in enumerate(rec.imu["frame"])}
    for j, i in enumerate(idx):
        k = lookup.get(int(i))
        if k is not None:
            rp[j] = rec.imu["roll_rad"][k], rec.imu["pitch_rad"][k]
            sig[j] = DEFAULT_IMU_SIGMA_RAD
    return rp, sig


def _undistorted(P, M, intr: CameraSetup):
    """Pixels of a pinhole camera (same focal length and principal point) where the lens has distortion."""
    if not any(intr.distortion):
        return P
    from occjax.geometry.camera import undistort

    return np.where(M[..., None], np.asarray(undistort(P, intr.camera())), P)


def _chunks(F, size):
    for s in range(0, F, size):
        yield s, min(F, s + size)


def solve_frames(
    points,
    world,
    mask,
    intr: CameraSetup,
    imu_rp,
    imu_sigma,
    method="joint",
    pixel_sigma=DEFAULT_PIXEL_SIGMA,
    paper_variant="paper",
    weights="none",
):
    """Solve F frames in fixed chunks. Returns dict of arrays: position (F,3), sigma (F,3), focal (F,),
    status (F,) str, rms_px (F,); joint method also rvec, tvec (F,3) (world -> camera, OpenCV) and
    cov (F, 9, 9) over :data:`COV_PARAMS`, NaN in the rows and columns of parameters a frame's solve
    did not estimate (focal length, principal point) and where not computed: one shape whatever
    the solve, so the model check can swap in a hypothesis solved with another parameter set."""
    F = points.shape[0]
    out = {
        "position": np.full((F, 3), np.nan),
        "sigma": np.full((F, 3), np.nan),
        "focal": np.full(F, np.nan),
        "status": np.empty(F, dtype=object),
        "rms": np.full(F, np.nan),
        "rvec": np.full((F, 3), np.nan),  # world->camera (joint); NaN: position-only fix (paper)
        "tvec": np.full((F, 3), np.nan),
        "cov": None,
        "sigma_focal": np.full(F, np.nan),  # px (joint with the focal length estimated)
        "cx": np.full(F, intr.cx),
        "cy": np.full(F, intr.cy),
    }
    per_led = np.ndim(pixel_sigma) == 4  # (F, N, 2, 2) per-LED centre covariances, px^2
    for s, e in _chunks(F, CHUNK_FRAMES):
        P, W, M = (pad_axis0(a[s:e], CHUNK_FRAMES) for a in (points, world, mask))
        RP, SG = pad_axis0(imu_rp[s:e], CHUNK_FRAMES), pad_axis0(imu_sigma[s:e], CHUNK_FRAMES)
        SG[e - s :] = np.inf
        if per_led:
            C = pad_axis0(np.asarray(pixel_sigma, float)[s:e], CHUNK_FRAMES)
            C[e - s :] = np.eye(2)
            noise = {"pixel_cov": C}
            sigma_frame = _frame_sigma(C, M)  # the paper pipeline's one sigma per frame
        else:
            noise, sigma_frame = {"pixel_sigma": pixel_sigma}, pixel_sigma
        if method == "joint":
            from occjax.geometry.solve import solve_batch

            sol = solve_batch(
                P,
                W,
                M,
                focal_px=intr.focal_px,
                focal_prior=intr.focal_prior,
                imu_rp=RP,
                imu_sigma_rad=SG,
                **noise,
                cx=intr.cx,
                cy=intr.cy,
                distortion=intr.lens,
            )
            n = e - s
            out["position"][s:e] = np.asarray(sol.position_m)[:n]
            out["sigma"][s:e] = np.asarray(sol.sigma_position_m)[:n]
            out["focal"][s:e] = np.asarray(sol.focal_px)[:n]
            out["rms"][s:e] = np.asarray(sol.rms_px)[:n]
            out["rvec"][s:e] = np.asarray(sol.rvec)[:n]
            out["sigma_focal"][s:e] = np.asarray(sol.sigma_focal_px)[:n]
            out["cx"][s:e], out["cy"][s:e] = np.asarray(sol.cx)[:n], np.asarray(sol.cy)[:n]
            out["status"][s:e] = status_name(np.asarray(sol.status)[:n])
            out["tvec"][s:e] = np.asarray(sol.tvec)[:n]
            cov = np.asarray(sol.cov)[:n]
            if out["cov"] is None:
                out["cov"] = np.full((F, len(COV_PARAMS), len(COV_PARAMS)), np.nan)
            k = cov.shape[-1]
            out["cov"][s:e, :k, :k] = cov
        else:
            from occjax.geometry.paper_pipeline import paper_pipeline_batch

            if intr.focal_px is None:
                raise ValueError("the paper method needs a known focal length (--focal-px, --calibration or camera.fx)")
            n = e - s
            P = _undistorted(P, M, intr)  # the paper's formulas are pinhole
            if weights == "emcee":
                res = _paper_emcee_weighted(
                    P[:n],
                    W[:n],
                    M[:n],
                    intr,
                    RP[:n],
                    SG[:n],
                    np.broadcast_to(sigma_frame, (len(P),))[:n],
                    paper_variant,
                )
                out["sigma"][s:e] = res.sigma_position_m
            else:
                res = paper_pipeline_batch(
                    P,
                    W,
                    M,
                    intr.focal_px,
                    RP[:, 0],
                    RP[:, 1],
                    intr.cx,
                    intr.cy,
                    pixel_sigma=sigma_frame,
                    variant=paper_variant,
                )
            out["position"][s:e] = np.asarray(res.position_m)[:n]
            out["focal"][s:e] = intr.focal_px
            out["status"][s:e] = status_name(np.asarray(res.status)[:n])
    return out


def _frame_sigma(cov, mask):
    """(B,) one LED-centre sigma (px) per frame from per-LED covariances (B, N, 2, 2): the rms of
    the kept LEDs' per-axis sigmas (the default where a frame has none)."""
    v = 0.5 * (cov[..., 0, 0] + cov[..., 1, 1])
    n = mask.sum(1)
    mean = np.where(n > 0, np.sum(np.where(mask, v, 0.0), 1) / np.maximum(n, 1), DEFAULT_PIXEL_SIGMA**2)
    return np.sqrt(mean)


class _Weighted:
    def __init__(self, pos, status, sigma):
        self.position_m, self.status, self.sigma_position_m = pos, status, sigma


def _paper_emcee_weighted(P, W, M, intr, RP, SG, pixel_sigma, variant):
    """Paper pipeline with eq. (19) weights from each frame's emcee posterior (one chain per frame).

    The posterior is over (C, R, f) with the known focal as a tight prior; its per-pair spreads of
    the anchor E and range EF give w_i (occjax.uncertainty.anchors); sigma is the posterior spread
    of the camera centre."""
    from occjax.geometry.paper_pipeline import paper_pipeline
    from occjax.geometry.ranging import all_pairs
    from occjax.uncertainty import make_frame, sample_posterior

    F, N = M.shape
    pairs = all_pairs(N).tolist()
    pos = np.full((F, 3), np.nan)
    status = np.full(F, int(Status.too_few_anchors))  # unless solved below
    sigma = np.full((F, 3), np.nan)
    for k in range(F):
        n = int(M[k].sum())  # frames_to_arrays puts the valid LEDs first
        if n < 3:
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # a short chain still gives usable weights
            data = make_frame(
                P[k, :n],
                W[k, :n],
                sigma_px=float(np.broadcast_to(pixel_sigma, (F,))[k]),
                principal_px=(intr.cx, intr.cy),
                gyro_rad=RP[k],
                sigma_gyro_rad=float(SG[k]),
                f_prior_px=intr.focal_px,
                sigma_f_px=1e-3 * intr.focal_px,
                distortion=intr.lens,
            )
            post = sample_posterior(data, n_walkers=32, max_steps=4000, seed=k)
        sub = {tuple(p): i for i, p in enumerate(all_pairs(n).tolist())}
        w = np.array([float(post.weights[sub[tuple(p)]]) if tuple(p) in sub else 0.0 for p in pairs])
        r = paper_pipeline(
            P[k],
            W[k],
            M[k],
            intr.focal_px,
            RP[k, 0],
            RP[k, 1],
            intr.cx,
            intr.cy,
            weights=w,
            pixel_sigma=pixel_sigma,
            variant=variant,
        )
        pos[k], status[k] = np.asarray(r.position_m), int(r.status)
        sigma[k] = np.sqrt(np.clip(np.diag(np.asarray(post.position_cov)), 0, None))
    return _Weighted(pos, status, sigma)


def locate_recording(
    rec, settings: LocateSettings | None = None, *, progress=None, stage=None, decoded=None, **options
) -> LocateResult:
    """Decode ``rec`` (an :class:`occjax.io.Recording`) and solve every frame.

    settings: a :class:`occjax.locate_settings.LocateSettings` (default: its defaults), with any of
    its fields overridden by ``options`` (e.g. ``method="paper"``): method "joint" (pose + focal,
    optimistix LM) or "paper" (pairwise ranging + trilateration; ``paper_variant`` "paper" as
    printed, "derived" or "rectified", see occjax.geometry.ranging). Returns per-frame results in
    the JSON shape of ``occjax locate``; every fix is model-checked (:mod:`occjax.model_check`).
    ``progress(n)`` is called as frames are decoded, ``stage("decoding" | "solving")`` as the work
    moves on. decoded: a :class:`occjax.decode.DecodeResult` of ``rec`` to use instead of decoding
    it (fault-injection studies and tests).

    A joint fix of a recording with several frames comes from the recording-level model
    (:mod:`occjax.geometry.recording`: the IMU's offsets and noise, one focal length, the
    rolling-shutter motion and the decoder's per-LED centre covariances, estimated with all
    frames' poses, the lens' distortion modelled); ``per_frame=True`` solves each frame on its own
    (as for a single photo). motion: "auto", "rolling-shutter" or "static": with "auto" both the
    rolling-shutter model and frames as instants are fitted and the likelier kept (the recording
    model; per frame :mod:`occjax.per_frame_motion`, the motion from the neighbouring fixes).
    pixel_sigma: the LED-centre noise (px); None: the decoder's per-LED covariances
    (:data:`DEFAULT_PIXEL_SIGMA` for an LED the decoder gave none, and for the paper method).
    """
    from occjax.decode import decode_recording

    st = (settings or LocateSettings()).replace(**options) if options else (settings or LocateSettings())
    method, weights, paper_variant, pixel_sigma = st.method, st.weights, st.paper_variant, st.pixel_sigma
    shared_focal, max_frames, per_frame, motion = st.shared_focal, st.max_frames, st.per_frame, st.motion
    msgs: list[str] = []
    imu_dropped = None  # why the recording model left the IMU out (every frame then rejects it)
    intr = resolve_intrinsics(rec, st.focal_px, st.calibration, st.estimate_focal or shared_focal)
    if method == "paper" and rec.imu is None:
        msgs.append("no imu.csv: the paper method assumes a level camera (roll = pitch = 0)")
    t0 = time.perf_counter()
    if stage:
        stage("decoding")
    source = _CountingRecording(rec, progress) if progress else rec
    dec, caught = decoded, []
    if dec is None:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            dec = decode_recording(source, max_frames=max_frames)
    msgs.extend(dec.warnings)
    msgs.extend(str(w.message) for w in caught if str(w.message) not in msgs)
    t1 = time.perf_counter()
    led_map = rec.led_positions()
    idx, pts, world, mask, ids = frames_to_arrays(dec.frames, led_map)
    imu_rp, imu_sigma = imu_priors(rec, idx)
    had_imu = np.isfinite(imu_sigma)
    recording_model = method == "joint" and not per_frame and len(idx) > 1
    if stage:
        stage("solving")
    recording = None
    if recording_model:
        sol, chk_in, recording, rec_intr, gross, imu_dropped = _recording_model(
            rec, dec, idx, pts, world, mask, ids, intr, imu_rp, imu_sigma, pixel_sigma, motion, msgs,
            smooth=st.smooth,
        )  # fmt: skip
        if gross:
            msgs.append(f"{gross}: the recording model is set aside, every frame is solved on its own")
            recording["set_aside"] = gross
            recording_model = False
        else:
            msgs.extend(recording_notes(recording))
            intr = rec_intr
            pts, imu_rp, imu_sigma = chk_in["points"], chk_in["imu_rp"], chk_in["imu_sigma"]
            mask, pixel_noise = chk_in["mask"], chk_in["pixel_cov"]
    if not recording_model:
        if shared_focal and method == "joint" and intr.focal_px is None and len(idx):
            intr = _shared_focal(pts, world, mask, intr, imu_rp, imu_sigma, pixel_sigma or DEFAULT_PIXEL_SIGMA, msgs)
        # per frame: the decoder's per-LED centre covariances (--pixel-sigma: one given noise for
        # every LED instead; DEFAULT_PIXEL_SIGMA where the decoder has none), to which the
        # frame-start shift adds its own
        # (the paper method keeps the fixed default: its ranging formulas are approximations, exact
        # only for a level camera, whose error its noise model does not contain)
        pixel_noise = centre_covariances(
            dec.frames, ids, pts.shape[1], pixel_sigma or (DEFAULT_PIXEL_SIGMA if method == "paper" else None)
        )
        sol = solve_frames(pts, world, mask, intr, imu_rp, imu_sigma, method, pixel_noise, paper_variant, weights)
        if method == "joint" and imu_dropped is None and had_imu.any():
            imu_dropped = per_frame_imu_gross(pts, world, mask, imu_rp, imu_sigma, pixel_noise, intr)
            if imu_dropped:
                # an IMU the frames' own vision contradicts grossly (units, axes) is left out of every
                # frame: where the image cannot test it (3 LEDs, a blurred walk) it would decide the fix
                msgs.append(imu_dropped)
                imu_sigma = np.full(len(idx), np.inf)
                sol = solve_frames(pts, world, mask, intr, imu_rp, imu_sigma, method, pixel_noise, paper_variant, weights)
    conflict = focal_conflict(rec, intr, msgs)

    def check(sol, pts, noise, msgs):
        return check_and_repair(
            sol,
            pts,
            world,
            mask,
            ids,
            imu_rp,
            imu_sigma,
            solve=lambda P, W, M, RP, SG, sigma, free_focal=False: solve_frames(
                P,
                W,
                M,
                dataclasses.replace(intr, focal_px=None) if free_focal else intr,
                RP,
                SG,
                method,
                sigma,
                paper_variant,
            ),
            pixel_sigma=noise,
            focal_prior=intr.focal_prior,
            estimate_focal=method == "joint" and intr.focal_px is None,
            position_only=method == "paper",
            image_area_px2=float(rec.width * rec.height),
            alternatives=decoder_alternatives(dec, ids, led_map),
            conflict=conflict,
            msgs=msgs,
            focal_fixed=intr.focal_px if method == "joint" else None,
            distortion=intr.lens,
        )

    checks, frame_start = None, None
    if not recording_model and len(idx):
        solve = lambda P, noise, how=method: solve_frames(
            P, world, mask, intr, imu_rp, imu_sigma, how, noise, paper_variant, weights
        )
        sol, checks, pts, pixel_noise, frame_start = _per_frame_models(
            rec,
            idx,
            pts,
            world,
            mask,
            ids,
            intr,
            sol,
            pixel_noise,
            imu_rp,
            imu_sigma,
            method,
            motion,
            solve,
            check,
            msgs,
        )
    if checks is None:
        checks = check(sol, pts, pixel_noise, msgs)
    if frame_start is not None:
        from occjax.per_frame_motion import motion_tested

        ref = sol if method == "joint" and sol.get("cov") is not None else solve(pts, pixel_noise, "joint")
        tested = motion_tested(frame_start, ref["rvec"], ref["position"], ref["cov"])  # the paper method: its joint twin
        _motion_untested(sol, checks, frame_start.motion_unknown, msgs, _track_reasons(frame_start, tested.reason, msgs))
    if recording_model:
        note_rejected_leds(checks, chk_in["rejected"], ids)
        note_pixel_factor(checks, sol, recording)
    if imu_dropped:
        note_rejected_imu(checks, had_imu, imu_dropped)
    prior = None if conflict else untested_focal(rec, intr)
    if prior is not None and len(idx):
        _focal_untested(
            sol, checks, prior, pts, world, mask, imu_rp, imu_sigma, pixel_noise, intr, method, paper_variant, msgs
        )
    t2 = time.perf_counter()
    frames = _frame_records(rec, dec, idx, ids, sol, checks)
    return LocateResult(
        frames, dec.tracks, intr.as_dict(), method, {"decode_s": t1 - t0, "solve_s": t2 - t1}, msgs, recording
    )


def _recording_model(
    rec, dec, idx, pts, world, mask, ids, intr, imu_rp, imu_sigma, pixel_sigma, motion, msgs, smooth=False
):
    """The recording-level model of the decoded frames: ``(sol, check_inputs, recording, intr, gross,
    imu_dropped)``. gross: why the model must be set aside (None: kept); imu_dropped: why the IMU
    was left out (None: used). A gross fault with an IMU whose estimated noise or offsets, or
    (a fit that failed with it) the per-frame fixes' vision, contradict it grossly: the model is
    solved again without the IMU (its motion and focal kept) and kept if that passes. smooth: the
    smoothed trajectory (:mod:`occjax.geometry.smooth_prior`)."""
    args = (rec, dec.frames, idx, pts, world, mask, ids, intr, imu_rp, imu_sigma, pixel_sigma, motion, msgs)
    sol, chk_in, recording, rec_intr = solve_recording_frames(*args, smooth=smooth)
    gross = gross_fault(recording)
    had_imu = np.isfinite(imu_sigma)
    if not (gross and had_imu.any()):
        return sol, chk_in, recording, rec_intr, gross, None
    contradicted = imu_gross_fault(recording) or _imu_contradicted(
        dec, ids, pts, world, mask, intr, imu_rp, imu_sigma, pixel_sigma
    )
    if not contradicted:
        return sol, chk_in, recording, rec_intr, gross, None
    sol2, chk2, recording2, rec_intr2 = solve_recording_frames(*args, use_imu=False, smooth=smooth)
    gross2 = gross_fault(recording2)
    if gross2 is not None:
        return sol, chk_in, recording, rec_intr, f"{gross}; without the IMU: {gross2}", None
    off = imu_offsets(sol2, imu_rp, had_imu)
    dropped = imu_dropped_note(gross, off)
    msgs.append(dropped)
    recording2["imu_rejected"] = {"reason": gross, **off}
    return sol2, chk2, recording2, rec_intr2, None, dropped


def _frame_records(rec, dec, idx, ids, sol, checks) -> list[dict]:
    """One JSON record per frame of ``rec`` (solved frames (F,) and the decoder's skipped ones),
    sorted by frame index: status, fix, sigma, attitude, covariance, the check's fields, and the
    error against ``truth.csv`` where the recording has one."""
    truth = {}
    if rec.truth is not None:
        truth = {
            int(f): np.array([x, y, z])
            for f, x, y, z in zip(rec.truth["frame"], rec.truth["x_m"], rec.truth["y_m"], rec.truth["z_m"], strict=True)
        }
    t_frames, _ = rec.frame_times()
    from occjax.geometry.rotation import R_wc_to_attitude_np, so3_exp_np

    rv = sol["rvec"]
    att = np.stack(R_wc_to_attitude_np(np.swapaxes(so3_exp_np(np.nan_to_num(rv)), -1, -2)), -1)  # (F, 3)
    frames = []
    for k, i in enumerate(idx):
        status = sol["status"][k]
        ok = status == "ok"
        has_fix = ok or status in ("inconsistent", "untestable", "unverified")  # numbers shown, flagged
        pos = sol["position"][k]
        err = float(np.linalg.norm(pos - truth[int(i)])) if ok and int(i) in truth else None
        fr = _frame_record(int(i), status, t_frames)
        fr.update(
            position_m=pos.tolist() if has_fix else None,
            focal_px=float(sol["focal"][k]) if has_fix else None,
            sigma_m=sol["sigma"][k].tolist() if has_fix and np.all(np.isfinite(sol["sigma"][k])) else None,
            leds=ids[k],
            error_m=err,
            rms_px=float(sol["rms"][k]) if has_fix and np.isfinite(sol["rms"][k]) else None,
            **checks[k],
        )
        if has_fix and np.all(np.isfinite(sol["rvec"][k])):
            fr.update(
                attitude_rad=att[k].tolist(),
                rvec=sol["rvec"][k].tolist(),
                tvec=sol["tvec"][k].tolist(),
            )
            cov = _estimated_cov(sol["cov"][k]) if sol["cov"] is not None else None
            if cov is not None:
                fr.update(cov=cov, cov_position_m2=cov["matrix"][3:6, 3:6].tolist())
                cov["matrix"] = cov["matrix"].tolist()
        frames.append(fr)
    for sk in dec.skipped:
        frames.append(_frame_record(sk["index"], f"skipped: {sk['reason']}", t_frames))
    frames.sort(key=lambda f: f["index"])
    return frames


COV_PARAMS = ("rot_x_rad", "rot_y_rad", "rot_z_rad", "x_m", "y_m", "z_m", "focal_px", "cx_px", "cy_px")
"""The joint solver's covariance parameters (geometry.solve.FrameSolution.cov): a small rotation
of the camera (rad; R_cw = exp([d]x) R_cw_hat), the camera centre (m, world), then the focal
length and the principal point (px) when they were estimated."""


def _estimated_cov(c) -> dict | None:
    """{"params", "matrix"} of a frame's (9, 9) NaN-padded covariance over the parameters its solve
    estimated (finite diagonal); None when the pose block is not finite."""
    keep = np.isfinite(np.diagonal(c))
    block = c[np.ix_(keep, keep)]
    if not keep[:6].all() or not np.all(np.isfinite(block)):
        return None
    return {"params": [n for n, k in zip(COV_PARAMS, keep, strict=True) if k], "matrix": block}


def _frame_record(index: int, status: str, t_frames) -> dict:
    """One frame of the locate result with every field present (None until filled), the model
    check's fields (occjax.model_check: chi2, dof, p_value, status_reason, rejected_*) included."""
    t = None
    if t_frames is not None and 0 <= index < len(t_frames) and np.isfinite(t_frames[index]):
        t = float(t_frames[index])
    return {
        "index": index,
        "t_s": t,
        "status": status,
        "position_m": None,
        "focal_px": None,
        "sigma_m": None,
        "attitude_rad": None,  # [roll, pitch, yaw]: R_wc = Rz(yaw) Ry(pitch) Rx(roll)
        "rvec": None,  # world -> camera (OpenCV)
        "tvec": None,
        "cov": None,  # {"params": the estimated COV_PARAMS (k), "matrix": k x k}
        "cov_position_m2": None,  # 3 x 3, world axes
        "leds": [],
        "error_m": None,
        "rms_px": None,
        **NO_CHECK,
        "focal_prior_px": None,  # sigma of a fixed focal nothing in the recording confirms (occjax.focal_check)
        "focal_image_sigma_px": None,  # that frame's own free-focal sigma (None: the image does not measure f)
    }


def _focal_untested(sol, checks, prior, pts, world, mask, imu_rp, imu_sigma, noise, intr, method, paper_variant, msgs):
    """A fixed focal length nothing in the recording confirms (:mod:`occjax.focal_check`): each
    fix's dependence on it (its derivative at the solution, with the LEDs and IMU the fix kept),
    the frame's own measurement of it, then the sigma and status that say so."""
    from occjax import focal_check

    kept = sol.get("kept") or {"mask": mask, "world": world, "imu_sigma": imu_sigma}
    use = np.where(kept["mask"].any(1)[:, None], kept["mask"], mask)
    g, s_image = focal_check.focal_dependence(
        sol,
        pts,
        kept["world"],
        use,
        imu_rp,
        kept["imu_sigma"],
        noise,
        prior["focal_px"],
        intr.lens,
        paper_variant if method == "paper" else None,
    )
    focal_check.apply(sol, checks, prior, g, s_image, msgs)


def _motion_untested(sol, checks, motion_unknown, msgs, untested=None):
    """A frame whose LED centres carry the unknown-motion covariance (no neighbour's fix gave its
    motion; ``motion_unknown`` (F,) bool) cannot be tested by its image: at that noise its priors decide the fix,
    and a faulty prior (an IMU in degrees) passes. Nor can a frame whose motion nothing tests
    (``untested`` (F,) object: the reason, :func:`occjax.per_frame_motion.motion_tested`; None: tested):
    the spread its centres carry for the motion grows with the motion, so a wrong one passes. Such a
    frame is ``unverified``, not ``ok``."""
    n = m = 0
    for k, fields in enumerate(checks):
        if sol["status"][k] != "ok":
            continue
        if motion_unknown[k]:
            n += 1
            reason = (
                "motion untested: no neighbouring fix gives this frame's rolling-shutter motion, its LED centres "
                "carry the recording's unknown-motion spread, and at that noise the image does not test the fix"
            )
        elif untested is not None and untested[k] is not None:
            m += 1
            reason = untested[k]
        else:
            continue
        sol["status"][k] = "unverified"
        fields["status_reason"] = f"{reason}; {fields['status_reason']}" if fields.get("status_reason") else reason
    if n:
        msgs.append(f"{n} frame(s) unverified: their rolling-shutter motion is unknown (no neighbouring fix gives it)")
    if m:
        msgs.append(
            f"{m} frame(s) unverified: their rolling-shutter motion is not tested (one-sided, or the velocities "
            "before and after the frame disagree)"
        )


def _track_reasons(fs, reason, msgs):
    """``reason`` (F,) object (:func:`occjax.per_frame_motion.motion_tested`), with the frames whose
    motion shifts the LEDs' own image tracks contradict (:func:`occjax.per_frame_motion.track_test`)
    given theirs: their motion is wrong, whatever its covariance says."""
    tt = fs.tracks
    if tt is None:
        return reason
    bad = tt.contradicted()
    if not bad.any():
        return reason
    reason = np.array(reason, dtype=object)
    for k in np.flatnonzero(bad):
        why = (
            "motion contradicted: the rolling-shutter shifts its neighbouring fixes give its LED centres disagree "
            f"with the LEDs' own image tracks over the neighbouring frames (chi2 {tt.chi2[k]:.3g} for {tt.dof[k]} "
            f"dof, p {tt.p_value[k]:.2g})"
        )
        reason[k] = why if reason[k] is None else f"{why}; {reason[k]}"  # (and the velocity test's, if it failed too)
    msgs.append(
        f"{int(bad.sum())} frame(s): the rolling-shutter motion from the neighbouring fixes contradicts the LEDs' image "
        "tracks (not ok)"
    )
    return reason


def _per_frame_models(
    rec, idx, pts, world, mask, ids, intr, sol, noise, imu_rp, imu_sigma, method, motion, solve, check, msgs
):
    """The per-frame path's measurement model beyond the instant (:mod:`occjax.per_frame_motion`):
    with LED diameters in the map, each centre is corrected from the disc outline's to the LED
    centre's image (through the lens where there is one);
    with a read-out time, the centres moved to the frame start where that is the likelier model.
    solve(points, noise, how=method) -> solve_frames' arrays; check(sol, points, noise, msgs) ->
    the model check. Returns (sol, checks or None (not yet checked), points, noise, the
    :class:`occjax.per_frame_motion.FrameStart` where the moved centres are used, else None:
    :func:`_motion_untested`)."""
    from occjax.per_frame_motion import frame_start_model, has_outline_offset, outline_centres

    outline = has_outline_offset(rec, ids, mask, intr)
    moving = motion != "static" and rec.row_time_s is not None
    if not (outline or moving):
        return sol, None, pts, noise, None

    def checked_joint(sol, points):
        first = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in sol.items()}
        if method != "joint":
            first = solve(points, noise, "joint")
        first_msgs: list[str] = []
        return first, check(first, points, noise, first_msgs), first_msgs

    first, first_checks, first_msgs = checked_joint(sol, pts)
    raw = pts
    if outline:
        pts, size = outline_centres(rec, ids, raw, world, mask, intr, first)
        msgs.append(
            f"per frame: LED centres corrected from the disc outline's centre to the LED centre's image "
            f"(median {size[0]:.3g} px, max {size[1]:.3g} px)"
        )
        sol = solve(pts, noise)
        first, first_checks, first_msgs = checked_joint(sol, pts)
    if moving:
        fs = frame_start_model(
            rec, idx, raw, world, mask, ids, intr, first, noise, imu_rp, imu_sigma, focal_prior=intr.focal_prior,
            static_points=pts,
        )  # fmt: skip
        use = motion == "rolling-shutter" or fs.preferred
        msgs.append(fs.note(use, gyro_for(rec, idx) is not None))
        if use:
            return solve(fs.points, fs.cov), None, fs.points, fs.cov, fs
    if method != "joint":
        return sol, None, pts, noise, None
    msgs.extend(first_msgs)
    return first, first_checks, pts, noise, None  # the instants, as checked


def _shared_focal(pts, world, mask, intr, imu_rp, imu_sigma, pixel_sigma, msgs):
    """One focal length for the whole recording: the bundle over its frames (occjax.calibrate)."""
    from occjax.calibrate import estimate_shared_focal

    f, sigma = estimate_shared_focal(
        pts,
        world,
        mask,
        cx=intr.cx,
        cy=intr.cy,
        imu_rp=imu_rp,
        imu_sigma=imu_sigma,
        pixel_sigma=pixel_sigma,
        distortion=intr.distortion,
    )
    msgs.append(f"shared focal length over the recording: {f:.1f} +- {sigma:.1f} px")
    src = f"shared over recording ({f:.1f} +- {sigma:.1f} px)"
    return dataclasses.replace(intr, focal_px=float(f), source=src, focal_prior=None)


# ---------------------------------------------------------------- the recording-level model

INIT_IMU_SIGMA_RAD = np.deg2rad(3.0)  # the per-frame start solves: the IMU only as a weak guide (it may be biased)
DEFAULT_FOCAL_START_PX = 1000.0  # the shared focal's start when nothing else gives one
GROSS_PIXEL_FACTOR = 3.0
"""The recording model is set aside (frames solved one by one, with the model check's hypothesis
search) when its LED centres scatter more than this times their decoder covariances: 9x the chi2,
a fault the frames share (LED map, IDs, focal length), not a noise level."""
GROSS_IMU_SIGMA_RAD = np.deg2rad(10.0)
"""... or when the IMU's estimated noise exceeds this (an IMU in other units or axes)."""
GROSS_BIAS_PRIOR_SIGMAS = 4.0
"""... or when an estimated IMU offset is this many of its prior sigmas off (BIAS_PRIOR_RAD)."""


def frame_times(rec, idx) -> tuple[np.ndarray, str]:
    """Start time (s) of each frame ``idx`` and where it came from (:meth:`occjax.io.Recording.frame_times`);
    (index, "frame index") when they are not known for every frame."""
    idx = np.asarray(idx, int)
    t, source = rec.frame_times()
    if t is None or not np.all(np.isfinite(t[idx])):
        return idx.astype(float), "frame index"
    return t[idx], source


def gyro_for(rec, idx) -> np.ndarray | None:
    """(F, 3) angular velocity (rad/s, camera axes) of each frame from imu.csv's wx/wy/wz_rad_s
    columns; NaN rows where a frame has none; None without a gyroscope."""
    if rec.imu is None or "wx_rad_s" not in rec.imu.dtype.names:
        return None
    w = np.stack([rec.imu[c] for c in ("wx_rad_s", "wy_rad_s", "wz_rad_s")], -1)
    if not np.isfinite(w).any():
        return None
    lookup = {int(f): k for k, f in enumerate(rec.imu["frame"])}
    out = np.full((len(idx), 3), np.nan)
    for j, i in enumerate(idx):
        if int(i) in lookup:
            out[j] = w[lookup[int(i)]]
    return out


def centre_covariances(decoded_frames, ids, n_slots, pixel_sigma=None) -> np.ndarray:
    """(F, N, 2, 2) px^2 covariance of each LED centre in the slots of :func:`frames_to_arrays`:
    the decoder's ``center_cov_px2``, or ``pixel_sigma^2 I`` (given, or where the decoder has none)."""
    F = len(ids)
    cov = np.broadcast_to(np.eye(2), (F, n_slots, 2, 2)).copy()
    for k, (fr, keys) in enumerate(zip(decoded_frames, ids, strict=True)):
        by_id = {led.get("id"): led for led in fr["leds"] if led.get("id") is not None}
        for j, i in enumerate(keys):
            c = by_id.get(i, {}).get("center_cov_px2")
            if pixel_sigma is not None or c is None:
                cov[k, j] = (pixel_sigma or DEFAULT_PIXEL_SIGMA) ** 2 * np.eye(2)
            else:
                cov[k, j] = c
    return cov


def solve_recording_frames(
    rec, decoded_frames, idx, pts, world, mask, ids, intr, imu_rp, imu_sigma, pixel_sigma, motion, msgs, use_imu=True,
    smooth=False,
):  # fmt: skip
    """All frames of a recording through :func:`occjax.geometry.recording.solve_recording`
    (use_imu False: without the IMU's attitude, roll, pitch and yaw; a gyroscope is kept; smooth:
    the smoothed trajectory, :mod:`occjax.geometry.smooth_prior`).

    Returns (sol: the arrays of :func:`solve_frames`; check inputs: the LED centres moved to each
    frame's start, the IMU with its estimated offsets removed and its estimated noise, the pixel
    noise for the model check; the recording's shared estimates as a dict; the intrinsics with the
    shared focal length)."""
    from occjax.geometry.recording import solve_recording
    from occjax.geometry.rotation import so3_exp_np

    F = len(idx)
    if not use_imu:
        imu_sigma = np.full(F, np.inf)
    init_sigma = np.where(np.isfinite(imu_sigma), INIT_IMU_SIGMA_RAD, np.inf)
    init = solve_frames(pts, world, mask, intr, imu_rp, init_sigma)
    f_init = None
    if intr.focal_px is None:
        # one start for the shared focal (the prior's mean, the nominal camera.fx, else the frames'
        # median: near-level frames alone leave f and depth free), and the start poses at it
        ok = np.array([s == "ok" for s in init["status"]])
        f_init = intr.focal_prior[0] if intr.focal_prior else rec.camera.get("fx")
        if f_init is None:
            f_init = float(np.median(init["focal"][ok])) if ok.any() else DEFAULT_FOCAL_START_PX
        init = solve_frames(pts, world, mask, dataclasses.replace(intr, focal_px=float(f_init)), imu_rp, init_sigma)
    cov = centre_covariances(decoded_frames, ids, pts.shape[1], pixel_sigma)
    has_rp = np.isfinite(imu_sigma)
    imu = np.zeros((F, 3))
    imu[:, :2] = imu_rp
    has_yaw = np.zeros(F, bool)
    if rec.imu is not None and use_imu:
        lookup = {int(f): k for k, f in enumerate(rec.imu["frame"])}
        for j, i in enumerate(idx):
            k = lookup.get(int(i))
            if k is not None and np.isfinite(rec.imu["yaw_rad"][k]):
                imu[j, 2], has_yaw[j] = rec.imu["yaw_rad"][k], True
    t_s, t_source = frame_times(rec, idx)
    R0 = so3_exp_np(np.nan_to_num(init["rvec"]))
    diam = {led["id"]: led.get("diameter_m") for led in rec.leds}
    radius = np.zeros(mask.shape)
    for k, keys in enumerate(ids):
        radius[k, : len(keys)] = [0.5 * (diam.get(i) or 0.0) for i in keys]
    res = solve_recording(
        pts, cov, world, mask, radius_m=radius,
        R0=R0, C0=init["position"], t_s=t_s,
        focal_px=intr.focal_px, focal_init_px=f_init, focal_prior=intr.focal_prior,
        cx=intr.cx, cy=intr.cy, distortion=intr.distortion if any(intr.distortion) else None,
        imu=imu if has_rp.any() or has_yaw.any() else None,
        imu_has=np.stack([has_rp, has_yaw], -1),
        gyro=gyro_for(rec, idx),
        readout_axis=rec.readout_axis, row_time_s=rec.row_time_s, exposure_s=rec.exposure_s,
        motion=motion, smooth=smooth,
    )  # fmt: skip
    if intr.focal_px is None:
        intr = dataclasses.replace(
            intr, focal_px=res.focal_px,
            source=f"shared over the recording ({res.focal_px:.1f} +- {res.sigma_focal_px:.1f} px)",
        )  # fmt: skip
    from occjax.geometry.status import status_name as _names

    sol = {  # writable copies: the model check updates them in place
        "position": np.array(res.position_m),
        "sigma": np.array(res.sigma_position_m),
        "focal": np.full(F, res.focal_px),
        "status": np.array(_names(res.status), dtype=object),
        "rms": np.array(res.rms_px),
        "rvec": np.array(res.rvec),
        "tvec": -np.einsum("fij,fj->fi", so3_exp_np(res.rvec), res.position_m),
        "cov": _pose_cov(res.cov_pose),
        "cx": np.full(F, intr.cx),
        "cy": np.full(F, intr.cy),
    }
    bias = np.nan_to_num(res.bias_rad)
    deg = lambda a: [None if not np.isfinite(v) else float(np.rad2deg(v)) for v in np.atleast_1d(a)]
    info = {
        "model": "recording",
        "motion": res.motion,
        "frame_times": t_source,
        "imu_bias_deg": deg(res.bias_rad),
        "imu_bias_sigma_deg": deg(res.sigma_bias_rad),
        "imu_sigma_deg": deg(res.sigma_imu_rad) if has_rp.any() else None,
        "imu_sigma_se_deg": deg(res.sigma_imu_se_rad) if has_rp.any() else None,
        "pixel_factor": res.pixel_factor,
        "pixel_factor_se": res.pixel_factor_se,
        "pixel_factor_applied": res.pixel_factor_applied,
        "focal_px": res.focal_px,
        "sigma_focal_px": res.sigma_focal_px,
        "loglik": res.loglik,
        "n_iter": res.n_iter,
        "converged": bool(np.all(res.status != int(Status.not_converged))),
        "nonfinite_frames": int(np.sum(res.status == int(Status.nonfinite))),
        "frames_set_aside": int(np.sum(res.set_aside)),
    }
    if res.process_noise is not None:
        from occjax.geometry.smooth_prior import GROUPS

        info["process_noise"] = {g: float(q) for g, q in zip(GROUPS, res.process_noise, strict=True)}
    check_in = {
        "mask": mask & ~res.rejected_leds,
        "rejected": [
            [(ids[k][j], float(res.led_residual_px[k, j])) for j in np.flatnonzero(res.rejected_leds[k])]
            for k in range(F)
        ],
        "points": res.uv_at_start,
        "imu_rp": imu_rp - bias[:2],
        "imu_sigma": np.where(has_rp, res.sigma_imu_rad[0], np.inf),
        "pixel_cov": cov * res.pixel_factor_applied**2,
        "pixel_sigma": float(np.sqrt(np.median(cov[mask][:, [0, 1], [0, 1]]))) * res.pixel_factor_applied
        if mask.any()
        else DEFAULT_PIXEL_SIGMA,
    }
    return sol, check_in, info, intr


def _pose_cov(cov_pose):
    """(F, 9, 9) over :data:`COV_PARAMS` from the recording model's (F, 6, 6) pose covariances
    (rotation increment of world->camera, camera centre; marginal over the shared parameters),
    NaN for the focal length and principal point (shared or known: ``recording.sigma_focal_px``)."""
    out = np.full((len(cov_pose), len(COV_PARAMS), len(COV_PARAMS)), np.nan)
    out[:, :6, :6] = cov_pose
    return out


def imu_gross_fault(info) -> str | None:
    """The part of :func:`gross_fault` that is the IMU's: its roll/pitch noise over
    :data:`GROSS_IMU_SIGMA_RAD`, or an offset :data:`GROSS_BIAS_PRIOR_SIGMAS` prior sigmas off
    (None: the IMU fits as a noise level)."""
    from occjax.geometry.recording import BIAS_PRIOR_RAD

    sig = info["imu_sigma_deg"]
    if sig and sig[0] is not None and sig[0] > np.rad2deg(GROSS_IMU_SIGMA_RAD):
        return f"the IMU's roll/pitch scatter {sig[0]:.3g} deg about the vision fixes"
    for name, b, prior in zip(("roll", "pitch", "yaw"), info["imu_bias_deg"], np.rad2deg(BIAS_PRIOR_RAD), strict=True):
        if b is not None and abs(b) > GROSS_BIAS_PRIOR_SIGMAS * prior:
            return f"the IMU's {name} offset comes out {b:.3g} deg (a phone's is within {prior:.3g} deg)"
    return None


def _imu_contradicted(dec, ids, pts, world, mask, intr, imu_rp, imu_sigma, pixel_sigma) -> bool:
    """The per-frame fixes (vision and IMU) contradict the IMU grossly (:func:`per_frame_imu_gross`)."""
    noise = centre_covariances(dec.frames, ids, pts.shape[1], pixel_sigma)
    return per_frame_imu_gross(pts, world, mask, imu_rp, imu_sigma, noise, intr) is not None


def imu_offsets(sol, imu_rp, had_imu) -> dict:
    """The IMU's roll/pitch against the vision-only fixes ``sol`` (deg, fitted - IMU, over the
    frames with a finite fix and an IMU row): median offset (2,), robust scatter (1.4826 MAD, (2,))
    and the number of frames."""
    rv = np.asarray(sol["rvec"], float)
    use = had_imu & np.all(np.isfinite(rv), 1)
    if not use.any():
        return {"imu_offset_deg": None, "imu_scatter_deg": None, "n_frames": 0}
    _, med, mad = _vision_minus_imu(rv[use], np.asarray(imu_rp, float)[use])
    return {"imu_offset_deg": np.rad2deg(med).tolist(), "imu_scatter_deg": np.rad2deg(mad).tolist(), "n_frames": int(use.sum())}


def _vision_minus_imu(rvec, imu_rp):
    """Roll/pitch of the fixes' rotations ``rvec`` (n, 3) (camera-to-world rotation vectors) minus
    the IMU's ``imu_rp`` (n, 2), rad, wrapped to (-pi, pi]: the differences (n, 2), their median
    (2,) and robust scatter (1.4826 MAD, (2,))."""
    from occjax.geometry.rotation import R_wc_to_attitude_np, so3_exp_np

    att = np.stack(R_wc_to_attitude_np(np.swapaxes(so3_exp_np(rvec), -1, -2)), -1)[:, :2]
    d = (att - imu_rp + np.pi) % (2 * np.pi) - np.pi
    med = np.median(d, 0)
    return d, med, 1.4826 * np.median(np.abs(d - med), 0)


def imu_dropped_note(reason, off) -> str:
    """One line for a recording whose IMU the recording model left out (``reason``: the fit's
    fault with it; ``off``: :func:`imu_offsets` against the fit without it)."""
    if off["imu_offset_deg"] is None:
        what = "no frame to compare"
    else:
        (b0, b1), (s0, s1) = off["imu_offset_deg"], off["imu_scatter_deg"]
        what = (
            f"vision - IMU over {off['n_frames']} frames: roll {b0:.3g}, pitch {b1:.3g} deg, "
            f"scatter {s0:.3g} / {s1:.3g} deg"
        )
    return (
        f"the IMU contradicts vision ({reason} with it; {what}): wrong units or axes, or not this camera's; "
        "the recording model is solved without it (every frame: rejected_priors [\"imu\"])"
    )


MIN_GROSS_IMU_FRAMES = 5
"""The per-frame path judges the IMU as a whole (:func:`per_frame_imu_gross`) from at least this
many frames whose vision tests it."""


def per_frame_imu_gross(pts, world, mask, imu_rp, imu_sigma, noise, intr) -> str | None:
    """Why the IMU is grossly wrong for the whole recording (None: it is not), judged against the
    frames whose vision alone is tested and passes (:func:`solve_frames` without the IMU, then the
    model check with dof > 0: >= 4 LEDs with f known; a fault of the map or of the focal length
    fails there and says nothing about the IMU): at least :data:`MIN_GROSS_IMU_FRAMES` such frames,
    most of them with the IMU's roll/pitch beyond 3.3 sigma of the vision attitude (the IMU's sigma
    and the fix's rotation sigma), and the differences (vision - IMU) with a median beyond
    :data:`GROSS_BIAS_PRIOR_SIGMAS` offset prior sigmas or a robust scatter (1.4826 MAD) beyond
    :data:`GROSS_IMU_SIGMA_RAD`: the limits the recording model applies to its estimated offsets
    and noise (:func:`imu_gross_fault`)."""
    from occjax.geometry.check import ALPHA, check_solutions, observations
    from occjax.geometry.recording import BIAS_PRIOR_RAD

    has = np.isfinite(imu_sigma)
    if int(has.sum()) < MIN_GROSS_IMU_FRAMES:
        return None
    none = np.full(len(pts), np.inf)
    vis = solve_frames(pts, world, mask, intr, imu_rp, none, "joint", noise)
    o = observations(pts, world, mask, noise, imu_rp, none, intr.focal_prior if intr.focal_px else None)
    chk, _ = check_solutions(
        vis["position"], vis["rvec"], vis["focal"], vis["cx"], vis["cy"], o, intr.focal_px is None, ALPHA, intr.lens
    )
    rv = np.asarray(vis["rvec"], float)
    trusted = (
        has & (np.asarray(vis["status"], dtype=object) == "ok") & np.asarray(chk.passed, bool)
        & (np.asarray(chk.dof) > 0) & np.all(np.isfinite(rv), 1)
    )  # fmt: skip
    n = int(trusted.sum())
    if n < MIN_GROSS_IMU_FRAMES:
        return None
    d, med, scatter = _vision_minus_imu(rv[trusted], np.asarray(imu_rp, float)[trusted])
    rot = np.nan_to_num(np.asarray(vis["cov"], float)[trusted][:, :3, :3], nan=np.inf)
    s_rot = np.sqrt(np.max(np.diagonal(rot, axis1=1, axis2=2), 1))
    off = np.linalg.norm(d, axis=1) > 3.3 * np.sqrt(np.asarray(imu_sigma, float)[trusted] ** 2 + s_rot**2)
    gross = np.any(np.abs(med) > GROSS_BIAS_PRIOR_SIGMAS * BIAS_PRIOR_RAD[:2]) or np.any(scatter > GROSS_IMU_SIGMA_RAD)
    if 2 * int(off.sum()) <= n or not gross:
        return None
    m, sc = np.rad2deg(med), np.rad2deg(scatter)
    return (
        f"the IMU contradicts vision in {int(off.sum())} of {n} frames whose vision alone is tested (vision - IMU: "
        f"median roll {m[0]:.3g}, pitch {m[1]:.3g} deg, scatter {sc[0]:.3g} / {sc[1]:.3g} deg; a phone's offset is "
        f"within {np.rad2deg(BIAS_PRIOR_RAD[0]):.3g} deg): wrong units or axes, or not this camera's; every frame is "
        "solved without it (rejected_priors [\"imu\"])"
    )


def note_rejected_imu(checks, had_imu, note):
    """Every frame that had an IMU attitude (``had_imu`` (F,) bool) and a checked fix says that the
    recording model left the IMU out."""
    for k, fields in enumerate(checks):
        if fields.get("sigma_scale") is None or not had_imu[k]:
            continue
        if "imu" not in fields["rejected_priors"]:
            fields["rejected_priors"] = fields["rejected_priors"] + ["imu"]
        fields["status_reason"] = f"{fields['status_reason']}; {note}" if fields.get("status_reason") else note


def gross_fault(info) -> str | None:
    """Why the recording model's fit is not a noise level (None: it is): its LED centres scatter
    over :data:`GROSS_PIXEL_FACTOR` times their covariances, its IMU noise exceeds
    :data:`GROSS_IMU_SIGMA_RAD`, or an IMU offset is :data:`GROSS_BIAS_PRIOR_SIGMAS` prior sigmas
    off; or the fit did not converge or is not finite (a non-finite covariance is always a fault). Such a fault (LED map, IDs, focal length) is for
    the per-frame model check; where the IMU is implicated (:func:`imu_gross_fault`, or the per-frame
    fixes' vision contradicting it, :func:`per_frame_imu_gross`), :func:`locate_recording` first
    solves the recording model again without the IMU."""
    if not info["converged"]:
        return "the recording model's fit did not converge"
    if not np.isfinite(info["pixel_factor"]):
        return "the recording model's fit is not finite"
    if info.get("nonfinite_frames"):
        return f"the recording model's covariance is not finite in {info['nonfinite_frames']} frames"
    if info["pixel_factor"] > GROSS_PIXEL_FACTOR:
        return f"the LED centres scatter {info['pixel_factor']:.3g}x their decoder covariance over the recording"
    return imu_gross_fault(info)


def recording_notes(info) -> list[str]:
    """The recording model's shared estimates in words (for the result's warnings)."""
    out = []
    if info["imu_sigma_deg"] is not None:
        (b0, b1), (s0, s1) = info["imu_bias_deg"][:2], info["imu_bias_sigma_deg"][:2]
        out.append(
            f"IMU estimated with the recording: roll/pitch offsets ({b0:.2f}, {b1:.2f}) +- ({s0:.2f}, {s1:.2f}) deg, "
            f"noise {info['imu_sigma_deg'][0]:.2f} deg"
        )
    if pixel_factor_applies(info):
        out.append(pixel_factor_note(info))
    return out


def pixel_factor_applies(info) -> bool:
    """The recording's LED centres scatter significantly (2 standard errors) more, or less, than
    their covariances, and the recording model's sigma carries the factor
    (:func:`occjax.geometry.recording.applied_pixel_variance`)."""
    pf, se = info["pixel_factor"], info["pixel_factor_se"]
    return abs(pf - 1.0) > 2.0 * se and info.get("pixel_factor_applied", pf) != 1.0


def pixel_factor_note(info) -> str:
    pf = info.get("pixel_factor_applied", info["pixel_factor"])
    return (
        f"the recording's LED centres scatter {info['pixel_factor']:.3g}x their decoder covariance "
        f"(+- {info['pixel_factor_se']:.2g}): sigma scaled by {pf:.3g}"
    )


def note_pixel_factor(checks, sol, info):
    """Every frame says when its sigma carries the recording's pixel variance factor
    (``sigma_scale`` multiplied by it, ``status_reason`` extended)."""
    if not pixel_factor_applies(info):
        return
    note = pixel_factor_note(info)
    for fields in checks:
        if fields.get("sigma_scale") is None:  # no fix checked
            continue
        fields["sigma_scale"] = fields["sigma_scale"] * info.get("pixel_factor_applied", info["pixel_factor"])
        fields["status_reason"] = f"{fields['status_reason']}; {note}" if fields.get("status_reason") else note


def note_rejected_leds(checks, rejected, ids):
    """Add the LEDs the recording model rejected (per frame: [(id, residual px)]) to each frame's
    ``rejected_leds`` and ``status_reason``."""
    for fields, rej in zip(checks, rejected, strict=True):
        if not rej:
            continue
        fields["rejected_leds"] = fields.get("rejected_leds", []) + [
            {"id": int(i), "reason": f"recording model: residual {px:.2f} px contradicts its covariance"}
            for i, px in rej
        ]
        note = "LED " + ", ".join(str(i) for i, _ in rej) + " rejected by the recording model"
        fields["status_reason"] = f"{fields['status_reason']}; {note}" if fields.get("status_reason") else note

"""Focal length (and principal point, lens distortion) from recordings: decode -> static poses -> bundle.

One entry point shared by ``occjax calibrate`` and the Python API::

    run = calibrate_recordings(["cal/"])          # or Recording objects
    run.result.focal_px, run.result.sigma_focal_px, run.result.summary()

The initial focal length is ``f_init`` (px), else the device database entry of ``device``, else
the recordings' ``camera.fx``, else homographies of the tilted poses (Zhang); the estimate itself
comes from the data (docs/calibration.md). The lens (OpenCV k1, k2, p1, p2, k3) is the recordings'
camera block unless given; ``fit_distortion`` names the coefficients estimated with f.
"""

from __future__ import annotations

import dataclasses

from occjax.calibrate.capture import (
    CaptureArrays,
    build_arrays,
    detections_from_decode,
    poses_from_detections,
    read_points_csv,
)
from occjax.calibrate.devices import device_intrinsics
from occjax.calibrate.focal import FocalResult, calibrate_focal
from occjax.calibrate.identifiability import DEFAULT_MAX_SIGMA_CORNER_PX
from occjax.geometry.camera import distortion_coefficients


@dataclasses.dataclass
class CalibrationRun:
    result: FocalResult | None  # None only on the run attached to a CalibrationError
    arrays: CaptureArrays  # the bundle's inputs (poses, pooled points, sigmas)
    f_init: float | None
    f_init_source: str | None  # "f_init", "device <model>", "meta.json camera.fx" or None (homography)
    notes: list


def initial_focal(recs, resolution, f_init=None, device=None) -> tuple[float | None, str | None, list]:
    """(f_init px or None, where it came from, notes) by the rule of the module docstring."""
    if f_init is not None:
        return float(f_init), "f_init", []
    if device:
        return float(device_intrinsics(device, resolution)["focal_px"]), f"device {device}", []
    fx = [rec.camera.get("fx") for rec in recs]
    if not fx or any(f is None for f in fx):
        return None, None, []
    notes = []
    if max(fx) > 1.02 * min(fx):
        notes.append(f"the recordings' camera.fx differ ({', '.join(f'{f:g}' for f in fx)}): starting from the first")
    return float(fx[0]), "meta.json camera.fx", notes


def camera_distortion(recs) -> tuple:
    """The recordings' camera-block distortion (k1, k2, p1, p2, k3) (zeros when absent); they must agree."""
    ds = [distortion_coefficients(rec.camera) or (0.0,) * 5 for rec in recs]
    if any(d != ds[0] for d in ds):
        raise ValueError(f"the recordings' camera distortion differs ({ds}): calibrate them separately")
    return ds[0] if ds else (0.0,) * 5


def calibrate_recordings(
    recordings,
    *,
    points=None,
    fit_principal_point: bool = False,
    f_init: float | None = None,
    device: str | None = None,
    loss: str = "huber",
    segments: bool = True,
    min_frames: int = 3,
    max_rel_sigma_f: float = 0.02,
    sigma_px: float | None = None,
    distortion=None,
    fit_distortion=(),
    max_sigma_corner_px: float = DEFAULT_MAX_SIGMA_CORNER_PX,
    progress=None,
) -> CalibrationRun:
    """Calibrate from recordings (paths or :class:`occjax.io.Recording`) of a known LED map held
    still at several tilted poses. points: a ``frame,id,u_px,v_px[,sigma_px]`` CSV instead of
    decoding (one recording). progress: optional :class:`occjax.cli._progress.Progress`-like
    object (``stage``, ``frames``). distortion: OpenCV (k1, k2, p1, p2, k3) of the lens (default: the
    recordings' camera block; the start of the fitted terms); fit_distortion: the terms to estimate
    (e.g. ``("k1",)``), refused when the capture set leaves the corner displacement uncertain by more
    than ``max_sigma_corner_px``. Raises CalibrationError when the focal length (or the fitted lens)
    is not determined (the message says why and what capture would fix it)."""
    from occjax.decode import decode_recording
    from occjax.io import Recording, read_recording

    recs = [r if isinstance(r, Recording) else read_recording(r) for r in recordings]
    if not recs:
        raise ValueError("give one or more recordings")
    if points is not None and len(recs) != 1:
        raise ValueError("points go with exactly one recording")
    per = []
    for rec in recs:
        if points is not None:
            dets = read_points_csv(points, rec.n_frames)
        else:
            tones = getattr(rec.modulation, "tones", None)  # tone beacons: id -> Hz
            src = rec
            if progress is not None:
                progress.stage(f"decoding {rec.n_frames} frames of {rec.path}", f"decoded {rec.path}")
                src = progress.frames(rec, "decoding")
            dets = detections_from_decode(decode_recording(src), tones)
        dets += [[] for _ in range(rec.n_frames - len(dets))]
        pts, segs, sdet = poses_from_detections(dets, rec.imu, segment=segments, min_frames=min_frames)
        per.append(
            dict(
                points=pts,
                segments=segs,
                leds=rec.led_positions(),
                # the decoder's centres are the discs' outline centres (given points: as they are)
                radii=None if points is not None else {led["id"]: 0.5 * float(led.get("diameter_m") or 0.0) for led in rec.leds},
                resolution=(rec.width, rec.height),
                name=str(rec.path),
                n_frames=rec.n_frames,
                sigma_det=sdet,
            )
        )
    arr = build_arrays(per)
    f0, source, notes = initial_focal(recs, arr.resolution, f_init, device)
    sigma = arr.sigma if sigma_px is None else arr.sigma * 0 + sigma_px
    if progress is not None:
        progress.stage(
            f"bundle adjustment over {len(arr.poses)} static poses (the first run compiles the solver, later runs "
            "load it from the cache)",
            "bundle adjustment",
        )
    from occjax.calibrate.errors import CalibrationError

    try:
        r = calibrate_focal(
            arr.world,
            arr.uv,
            arr.mask,
            sigma,
            image_size=arr.resolution,
            fit_principal_point=fit_principal_point,
            f_init=f0,
            loss=loss,
            max_rel_sigma_f=max_rel_sigma_f,
            distortion=camera_distortion(recs) if distortion is None else tuple(distortion),
            fit_distortion=tuple(fit_distortion or ()),
            max_sigma_corner_px=max_sigma_corner_px,
            radius_m=arr.radius,
        )
    except CalibrationError as exc:
        exc.run = CalibrationRun(None, arr, f0, source, notes)  # what was tried, for the caller's report
        raise
    finally:
        if progress is not None:
            progress.done()
    return CalibrationRun(r, arr, f0, source, notes)

"""Capture a recording (docs/recording-format.md) from a camera while the rig runs.

The camera is anything ``cv2.VideoCapture`` opens: a device index ("0"), a V4L2 path, a stream
URL or a video file (used by the tests). Exposure is set to manual where the backend allows
(``CAP_PROP_AUTO_EXPOSURE`` = 0.25 is V4L2's "manual"; what the camera reports back is stored, a
video file reports nothing). The recording's ``modulation`` and ``leds`` come from the rig's own
channel configuration, and ``rig_log.jsonl`` holds what the rig did and when each frame arrived.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from occjax.io import write_recording
from occjax.rig.driver import ChannelConfig, Rig
from occjax.rig.session import RigLog


@dataclasses.dataclass(frozen=True)
class LedPlacement:
    """Where a rig channel's LED hangs: world position in metres (recording convention)."""

    channel: int
    position_m: tuple[float, float, float]
    diameter_m: float | None = None

    @classmethod
    def parse(cls, text: str) -> LedPlacement:
        """``"CH:x,y,z"`` or ``"CH:x,y,z:diameter"``."""
        try:
            parts = text.split(":")
            xyz = tuple(float(v) for v in parts[1].split(","))
            if len(xyz) != 3 or len(parts) > 3:
                raise ValueError
            return cls(int(parts[0]), xyz, float(parts[2]) if len(parts) == 3 else None)
        except (ValueError, IndexError) as exc:
            raise ValueError(f"bad LED placement {text!r} (expected CH:x,y,z[:diameter_m])") from exc


def recording_meta(channels: list[ChannelConfig], placements: list[LedPlacement]) -> dict:
    """``modulation`` and ``leds`` of meta.json for the placed channels (one line code for all)."""
    if not placements:
        raise ValueError("no LED placements given")
    by_ch = {c.channel: c for c in channels}
    used = []
    for p in placements:
        if p.channel not in by_ch:
            raise ValueError(f"LED placement for channel {p.channel}: the rig has channels {sorted(by_ch)}")
        used.append(by_ch[p.channel])
    modes = {c.mode for c in used}
    if modes == {"fsk"}:
        keys = ("f0_hz", "f1_hz", "rate_hz", "bits", "framing")
        first = used[0]
        for c in used[1:]:
            diff = [k for k in keys if getattr(c, k) != getattr(first, k)]
            if diff:
                raise ValueError(
                    f"channels {first.channel} and {c.channel} differ in {diff}: a recording holds one line code"
                )
        modulation = {
            "scheme": "2fsook",
            "f0_hz": first.f0_hz,
            "f1_hz": first.f1_hz,
            "symbol_rate_hz": first.rate_hz,
            "id_bits": first.bits,
            "framing": first.framing,
        }
    elif modes == {"tone"}:
        modulation = {"scheme": "tone"}
    else:
        raise ValueError(f"placed channels must all be fsk or all tone, got modes {sorted(modes)}")
    leds = []
    for p, c in zip(placements, used, strict=True):
        led = {"id": c.id, "position_m": list(p.position_m), "channel": c.channel, "pin": c.pin}
        if p.diameter_m is not None:
            led["diameter_m"] = p.diameter_m
        if c.mode == "tone":
            led["tone_hz"] = c.f0_hz
        leds.append(led)
    ids = [d["id"] for d in leds]
    if len(set(ids)) != len(ids):
        raise ValueError(f"placed channels carry duplicate IDs {ids}: give each LED its own ID")
    return {"modulation": modulation, "leds": leds}


def open_camera(source, *, width=None, height=None, fps=None, exposure=None, manual_exposure=True):
    """Open a camera (index, path or URL) and apply the requested settings."""
    src = int(source) if isinstance(source, int) or str(source).isdigit() else str(source)
    cap = cv2.VideoCapture(src)
    if not cap.isOpened():
        raise OSError(f"cannot open camera {source!r}")
    if manual_exposure:
        cap.set(cv2.CAP_PROP_AUTO_EXPOSURE, 0.25)
    if exposure is not None:
        cap.set(cv2.CAP_PROP_EXPOSURE, float(exposure))
    if width:
        cap.set(cv2.CAP_PROP_FRAME_WIDTH, int(width))
    if height:
        cap.set(cv2.CAP_PROP_FRAME_HEIGHT, int(height))
    if fps:
        cap.set(cv2.CAP_PROP_FPS, float(fps))
    return cap


def _reported(cap) -> dict:
    props = {
        "auto_exposure": cv2.CAP_PROP_AUTO_EXPOSURE,
        "exposure": cv2.CAP_PROP_EXPOSURE,
        "fps": cv2.CAP_PROP_FPS,
        "width": cv2.CAP_PROP_FRAME_WIDTH,
        "height": cv2.CAP_PROP_FRAME_HEIGHT,
        "backend": cv2.CAP_PROP_BACKEND,
    }
    return {k: float(cap.get(v)) for k, v in props.items()}


def capture_recording(
    out: str | Path,
    *,
    camera,
    n_frames: int,
    placements: list[LedPlacement],
    rig: Rig | None = None,
    channels: list[ChannelConfig] | None = None,
    start_rig: bool = True,
    exposure=None,
    exposure_s: float | None = None,
    fps: float | None = None,
    width: int | None = None,
    height: int | None = None,
    intrinsics: dict | None = None,
    row_time_s: float | None = None,
    grayscale: bool = False,
    frame_format: str = "png",
    overwrite: bool = False,
) -> Path:
    """Capture ``n_frames`` into the recording ``out`` (written atomically by occjax.io).

    rig: a connected Rig (its channels define the LEDs; it is started unless start_rig=False);
    without one pass ``channels`` (what the LEDs are known to emit). exposure: the camera's own
    exposure value (backend units); exposure_s: the exposure time to record in meta.json.
    intrinsics: fx, fy, cx, cy (k1, k2) if known. Stops early if the camera runs out (a file).
    """
    if n_frames < 1:
        raise ValueError("n_frames must be >= 1")
    log = RigLog()
    version = None
    if rig is not None:
        prev_log, rig.log = rig.log, log
        version = dataclasses.asdict(rig.version())
        channels = rig.channels()
        log.add("config", channels=[c.as_dict() for c in channels], version=version)
        if start_rig:
            log.add("start", epoch=rig.start())
    elif channels is None:
        raise ValueError("need a rig or the channel configurations")
    else:
        log.add("config", channels=[c.as_dict() for c in channels], note="no rig connected")
    meta_rig = recording_meta(channels, placements)

    cap = open_camera(camera, width=width, height=height, fps=fps, exposure=exposure)
    try:
        ok, first = cap.read()
        if not ok:
            raise OSError(f"camera {camera!r} delivered no frame")
        t_first = time.time()
        reported = _reported(cap)
        h, w = first.shape[:2]
        meta = {
            "camera": {"width": int(w), "height": int(h), **(intrinsics or {})},
            **meta_rig,
            "capture": {
                "camera": str(camera),
                "requested": {"exposure": exposure, "fps": fps, "width": width, "height": height, "manual": True},
                "reported": reported,
                "host_start_unix_s": t_first,
            },
        }
        if rig is not None:
            meta["rig"] = {"port": rig.port, "version": version, "channels": [c.as_dict() for c in channels]}
        if exposure_s is not None:
            meta["exposure_s"] = float(exposure_s)
        if fps is not None:
            meta["fps"] = float(fps)
        elif reported["fps"] > 0:
            meta["fps"] = reported["fps"]
        if row_time_s is not None:
            meta["row_time_s"] = float(row_time_s)
        # filled in when the frames run out; non-empty now so write_recording keeps this very dict
        extra: dict[str, str] = {"rig_log.jsonl": ""}

        def frames() -> Iterator[np.ndarray]:
            img, t = first, t_first
            for i in range(n_frames):
                if i:
                    ok, img = cap.read()
                    t = time.time()
                    if not ok:
                        log.add("camera_ended", frames=i)
                        break
                log.add("frame", frame=i, t_unix_s=t, pos_msec=float(cap.get(cv2.CAP_PROP_POS_MSEC)))
                if grayscale and img.ndim == 3:
                    img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
                yield img
            if rig is not None:
                log.add("status", status=rig.status().raw)
            # write_recording writes extra files after the last frame: the log is complete here
            extra["rig_log.jsonl"] = log.jsonl()

        return write_recording(out, meta, frames(), frame_format=frame_format, extra_files=extra, overwrite=overwrite)
    finally:
        cap.release()
        if rig is not None:
            rig.log = prev_log

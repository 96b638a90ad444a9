"""The options of locating a recording, spelled once: :class:`LocateSettings` is what ``locate``,
``fit``, ``demo`` and their command-line interfaces share; the CLI options are generated from its
fields (:func:`add_arguments`) and checked where they enter (:meth:`LocateSettings.__post_init__`).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from dataclasses import dataclass, field, fields

DEFAULT_PIXEL_SIGMA = 0.3  # px, 1-sigma LED-centre noise assumed for the covariance (docs/decoder.md)
METHODS = ("joint", "paper")
PAPER_VARIANTS = ("paper", "derived", "rectified")
WEIGHTS = ("none", "emcee")
MOTIONS = ("auto", "rolling-shutter", "static")


def _opt(help: str, **cli):
    return field(default=cli.pop("default"), metadata={"help": help, **cli})


@dataclass(frozen=True)
class LocateSettings:
    """How a recording is located (each field is also a CLI option ``--field-name``)."""

    method: str = _opt(
        "joint: pose + focal by least squares on the image points (default); paper: Le & Jang's pairwise "
        "ranging + trilateration (needs a known focal length)",
        default="joint",
        choices=METHODS,
    )
    paper_variant: str = _opt(
        "paper method: eq. 6-15 as printed, with sign/foreshortening fixes, or tilt-rectified "
        "(docs/ranging-derivation.md)",
        default="paper",
        choices=PAPER_VARIANTS,
    )
    weights: str = _opt(
        "paper method: eq. 19 weights from an emcee posterior per frame", default="none", choices=WEIGHTS
    )
    focal_px: float | None = _opt("known focal length in pixels", default=None, type=float, metavar="PX")
    calibration: str | None = _opt(
        "occjax-calibration/1 file (from occjax calibrate): focal length, principal point, distortion",
        default=None,
        metavar="FILE",
    )
    estimate_focal: bool = _opt("estimate focal per frame even if camera.fx is known", default=False)
    shared_focal: bool = _opt("one focal length for the whole recording (bundle)", default=False)
    pixel_sigma: float | None = _opt(
        "LED-centre noise (px) for every LED (default: the decoder's per-LED covariance, "
        f"{DEFAULT_PIXEL_SIGMA} px where it has none)",
        default=None,
        type=float,
        metavar="PX",
    )
    per_frame: bool = _opt(
        "solve each frame on its own (as for a single photo) instead of the recording model (IMU offsets and "
        "noise, one focal length, rolling-shutter motion estimated with all frames; docs/recording-model.md)",
        default=False,
    )
    motion: str = _opt(
        "image each LED at the pose of its own read-out time, interpolated between frames (rolling-shutter; "
        "per frame: from the neighbouring fixes), or frames as instants (static); auto fits both and keeps the likelier",
        default="auto",
        choices=MOTIONS,
    )
    smooth: bool = _opt(
        "recording model: a smoothed trajectory, each frame's velocities estimated with its pose and a "
        "constant-velocity prior between frames whose process noise is estimated from the data (frames with "
        "2-3 LEDs, collinear ones included, are determined through their neighbours; docs/recording-model.md)",
        default=False,
    )
    max_frames: int | None = _opt("decode and solve at most the first N frames", default=None, type=int, metavar="N")

    def __post_init__(self):
        def bad(name, msg):
            raise ValueError(f"--{name.replace('_', '-')}: {msg}")

        for name, choices in (
            ("method", METHODS),
            ("paper_variant", PAPER_VARIANTS),
            ("weights", WEIGHTS),
            ("motion", MOTIONS),
        ):
            if getattr(self, name) not in choices:
                bad(name, f"must be one of {', '.join(choices)}, got {getattr(self, name)!r}")
        if self.focal_px is not None and not (_finite(self.focal_px) and self.focal_px > 0):
            bad("focal_px", f"must be a finite focal length > 0 px, got {self.focal_px!r}")
        if self.pixel_sigma is not None and not (_finite(self.pixel_sigma) and self.pixel_sigma > 0):
            bad("pixel_sigma", f"must be a finite noise level > 0 px, got {self.pixel_sigma!r}")
        if self.max_frames is not None and (isinstance(self.max_frames, bool) or int(self.max_frames) != self.max_frames or self.max_frames < 1):
            bad("max_frames", f"must be an integer >= 1, got {self.max_frames!r}")
        if self.weights == "emcee" and self.method != "paper":
            bad("weights", "emcee weights the paper pipeline's trilateration (eq. 19): use --method paper")

    def replace(self, **kw) -> LocateSettings:
        return dataclasses.replace(self, **kw)

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_args(cls, args: argparse.Namespace, **extra) -> LocateSettings:
        """The settings of parsed CLI arguments (options made by :func:`add_arguments`)."""
        return cls(**{f.name: getattr(args, f.name) for f in fields(cls)}, **extra)


def _finite(x) -> bool:
    try:
        return math.isfinite(float(x))
    except (TypeError, ValueError):
        return False


def add_arguments(parser: argparse.ArgumentParser, cls=LocateSettings) -> None:
    """Add one ``--field-name`` option per settings field to ``parser``."""
    for f in fields(cls):
        meta = f.metadata
        if "help" not in meta:
            continue
        flag = "--" + f.name.replace("_", "-")
        kw = {k: v for k, v in meta.items() if k in ("help", "choices", "type", "metavar")}
        if f.type in ("bool", bool):
            parser.add_argument(flag, action="store_true", **kw)
        else:
            parser.add_argument(flag, default=f.default, **kw)

"""The one status enumeration of every solver in :mod:`occjax.geometry` (errors as values).

Batched code returns an int32 array of :class:`Status` codes per frame; user-facing code turns
them into names with :func:`status_name`. Consumers decide only ``code == Status.ok`` (and
:func:`is_ok`), never by listing the failure codes, so a new reason (e.g. ``inconsistent``: the
model check of a fix against its own noise) is one new member here and one place that sets it;
nothing that reads statuses changes. Codes are stable (they are stored in result files).
"""

from __future__ import annotations

import enum

import numpy as np


class Status(enum.IntEnum):
    """Why a frame has (or has no) solution. The value is the int32 code in batched results."""

    ok = 0  # converged, well conditioned, every LED in front of the camera
    not_converged = 1  # the iteration stopped before a stationary point
    too_few_leds = 2  # < 3 LEDs, or fewer observations than unknowns
    nonfinite = 3  # NaN / inf in the solution
    ill_conditioned = 4  # information matrix (column-scaled) condition number > MAX_COND
    behind_camera = 5  # the solution puts a used LED behind the camera
    too_few_anchors = 6  # trilateration: fewer anchors than dimensions + 1
    degenerate_geometry = 7  # trilateration: the anchors' design matrix is ill conditioned
    inconsistent = 8  # the fix fails its model check (occjax.geometry.check): data contradict the noise model
    untestable = 9  # no redundancy (observations = parameters): nothing can test the fix against the model
    ambiguous = 10  # two hypotheses about the data (occjax.geometry.hypotheses) fit equally well, far apart
    unverified = 11  # the fix hangs on an input nothing tested (a given focal the recording and image do not confirm)


STATUS = {s.value: s.name for s in Status}
"""code -> name, for tables and JSON."""


def status_name(code) -> str | list[str]:
    """Name of a code (``int`` or 0-d array), or the list of names of an array of codes."""
    codes = np.asarray(code)
    if codes.ndim == 0:
        return STATUS.get(int(codes), f"unknown_{int(codes)}")
    return [STATUS.get(int(c), f"unknown_{int(c)}") for c in codes.ravel()]


def is_ok(code):
    """Boolean (array) ``code == Status.ok``."""
    return np.asarray(code) == Status.ok

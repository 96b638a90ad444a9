"""The measurement model and its solvers: one home for camera geometry.

The model layer is imported here (light: JAX only)::

    rotation     SO(3), IMU attitude convention, poses          (occjax.geometry.rotation)
    camera       intrinsics, projection                         (occjax.geometry.camera)
    status       the one status enumeration of every solver     (occjax.geometry.status)
    padding      ragged per-frame LEDs -> padded arrays, size buckets

Solvers and bounds are submodules, imported where used::

    ranging, trilateration, paper_pipeline   the paper's pipeline (eq. 2-19)
    pose_init, solve                         closed-form inits, joint pose + focal solver
    crlb                                     Fisher information / Cramer-Rao bounds
"""

from occjax.geometry.camera import intrinsics, project, world_to_camera
from occjax.geometry.padding import bucket, pad_axis0, pad_frames
from occjax.geometry.rotation import (
    R_wc_to_attitude,
    attitude_to_R_wc,
    camera_center,
    pose_from_attitude,
    rot_x,
    rot_y,
    rot_z,
    skew,
    so3_exp,
    so3_log,
)
from occjax.geometry.status import STATUS, Status, is_ok, status_name

__all__ = [
    "STATUS",
    "R_wc_to_attitude",
    "Status",
    "attitude_to_R_wc",
    "bucket",
    "camera_center",
    "intrinsics",
    "is_ok",
    "pad_axis0",
    "pad_frames",
    "pose_from_attitude",
    "project",
    "rot_x",
    "rot_y",
    "rot_z",
    "skew",
    "so3_exp",
    "so3_log",
    "status_name",
    "world_to_camera",
]

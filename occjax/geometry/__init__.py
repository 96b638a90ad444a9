"""The measurement model and its solvers: one home for camera geometry.

The model layer is imported here (light: JAX only)::

    rotation     SO(3), IMU attitude convention, poses          (occjax.geometry.rotation)
    camera       Camera = Intrinsics + distortion; project, undistort   (occjax.geometry.camera)
    observations the one container of a frame's measurements and priors  (occjax.geometry.observations)
    residual     the one residual function of the measurement model       (occjax.geometry.residual)
    status       the one status enumeration of every solver              (occjax.geometry.status)
    padding      ragged per-frame LEDs -> padded arrays, size buckets

Solvers and bounds are submodules, imported where used::

    ranging, trilateration, paper_pipeline   the paper's pipeline (eq. 2-19)
    pose_init, solve                         closed-form inits, joint pose + focal solver
    crlb                                     Fisher information / Cramer-Rao bounds (one builder)
"""

from occjax.geometry.camera import (
    AbstractDistortion,
    Camera,
    Intrinsics,
    NoDistortion,
    RadialTangential,
    distortion_from_coefficients,
    normalised_rays,
    pinhole,
    project,
    project_camera_points,
    undistort,
    world_to_camera,
)
from occjax.geometry.observations import Observations, array_module, make_observations
from occjax.geometry.padding import bucket, pad_axis0, pad_frames
from occjax.geometry.residual import prior_residuals, reprojection_residuals, residuals, wrap_angle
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
    "AbstractDistortion",
    "Camera",
    "Intrinsics",
    "NoDistortion",
    "Observations",
    "R_wc_to_attitude",
    "RadialTangential",
    "STATUS",
    "Status",
    "array_module",
    "attitude_to_R_wc",
    "bucket",
    "camera_center",
    "distortion_from_coefficients",
    "is_ok",
    "make_observations",
    "normalised_rays",
    "pad_axis0",
    "pad_frames",
    "pinhole",
    "pose_from_attitude",
    "prior_residuals",
    "project",
    "project_camera_points",
    "reprojection_residuals",
    "residuals",
    "rot_x",
    "rot_y",
    "rot_z",
    "skew",
    "so3_exp",
    "so3_log",
    "status_name",
    "undistort",
    "world_to_camera",
    "wrap_angle",
]

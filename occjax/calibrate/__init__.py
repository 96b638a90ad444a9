"""Camera calibration from captures: focal length / principal point (LED bundle), its
identifiability (CRLB), read-out time, a device database and the calibration file format.

Public API::

    calibrate_focal(world, uv, mask, sigma_px, image_size=..., ...) -> FocalResult
    estimate_shared_focal(pts, world, mask, cx=, cy=, imu_rp=, imu_sigma=, pixel_sigma=) -> (f, sigma)
    crlb(world, rvecs, tvecs, mask, focal_px, cx, cy, sigma_px) -> CRLB; plan(target_rel) -> dict
    calibrate_row_time(images, known_hz, ...) / combine_row_times(...) -> RowTimeResult
    static_segments(...) -> list[(start, stop)]
    find_device(model), device_intrinsics(model, resolution)
    load_calibration(path, width=None, height=None) -> dict; write_calibration(path, cal)
"""

from occjax.calibrate.devices import DeviceNotFound, device_intrinsics, find_device, list_devices
from occjax.calibrate.errors import CalibrationError
from occjax.calibrate.focal import FocalResult, arrays_from_points, calibrate_focal, estimate_shared_focal
from occjax.calibrate.identifiability import CRLB, check_identifiable, crlb, plan, random_capture_set
from occjax.calibrate.result import (
    FORMAT,
    load_calibration,
    make_calibration,
    merge_calibrations,
    scale_calibration,
    validate_calibration,
    write_calibration,
)

__all__ = [
    "CRLB",
    "FORMAT",
    "CalibrationError",
    "DeviceNotFound",
    "FocalResult",
    "arrays_from_points",
    "calibrate_focal",
    "check_identifiable",
    "crlb",
    "device_intrinsics",
    "estimate_shared_focal",
    "find_device",
    "list_devices",
    "load_calibration",
    "make_calibration",
    "merge_calibrations",
    "plan",
    "random_capture_set",
    "scale_calibration",
    "validate_calibration",
    "write_calibration",
]

"""Phone sensor frame -> the recording's camera attitude (docs/recording-format.md, imu.csv).

Device frame (Android's, also iOS's axes): x to the right of the screen, y up along the screen
(portrait), z out of the screen. The rear camera looks along -z. "up" below is the unit vector
opposite to gravity, in device coordinates (an Android gravity/accelerometer reading at rest
points up; iOS's gravity points down: the readers in :mod:`occjax.importer.sensorlog` flip it).

Camera frame of a stored image (OpenCV): x right, y down along the stored image, z forward. How
the stored image sits on the device (:func:`camera_axes`):
  - stored in the sensor's native (landscape) orientation: the sensor is mounted so that the image
    must be turned 90 deg clockwise to be upright on a portrait screen (Android's usual
    ``SENSOR_ORIENTATION`` = 90 for rear cameras; iPhones store the same way with EXIF
    orientation 6): x_cam = -y_dev, y_cam = -x_dev, z_cam = -z_dev; read-out along rows;
  - stored portrait (pixels turned upright by the phone): the phone was held upright in
    portrait: x_cam = x_dev, y_cam = -y_dev, z_cam = -z_dev (then turned by the EXIF
    orientation tag, if the file says it must be turned for display); read-out along columns.
Recording attitude: R_wc = Rz(yaw) Ry(pitch) Rx(roll) (camera to world, world z up), so the
third row of R_wc is up in camera coordinates: up_cam = (-sin p, cos p sin r, cos p cos r).
"""

from __future__ import annotations

import numpy as np

_AXES = {"x": 0, "y": 1, "z": 2}


def parse_axes(text: str) -> np.ndarray:
    """``"-y,-x"``: the camera's x and y axes in device axes -> R_dc (3, 3), columns = camera
    axes in device coordinates (z = x cross y, right-handed)."""
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 2:
        raise ValueError(f"camera axes {text!r}: expected two signed device axes like '-y,-x'")
    cols = []
    for p in parts:
        sign = -1.0 if p.startswith("-") else 1.0
        ax = p.lstrip("+-")
        if ax not in _AXES:
            raise ValueError(f"camera axes {text!r}: {p!r} is not one of x, y, z with an optional sign")
        v = np.zeros(3)
        v[_AXES[ax]] = sign
        cols.append(v)
    if abs(cols[0] @ cols[1]) > 0:
        raise ValueError(f"camera axes {text!r}: the two axes must be perpendicular")
    return np.stack([cols[0], cols[1], np.cross(cols[0], cols[1])], axis=1)


def camera_axes(width: int, height: int, orientation: int | None = None, native_landscape: bool = True):
    """(R_dc (3, 3), readout_axis, how) for a rear-camera image stored width x height with the
    EXIF orientation tag (see the module docstring; override with :func:`parse_axes`)."""
    if (width >= height) == native_landscape:  # the sensor's own orientation: the tag only says how to display it
        return parse_axes("-y,-x"), "rows", "stored in the sensor's native orientation, rows read out"
    if int(orientation or 1) != 1:
        raise ValueError(
            f"a {width}x{height} image turned against the sensor and EXIF orientation {orientation}: the camera "
            "axes are ambiguous; give them (camera_axes='-y,-x' style, --camera-axes)"
        )
    return parse_axes("x,-y"), "cols", "turned upright (portrait) by the phone, columns read out"


def roll_pitch_from_up(up_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) up vectors in camera coordinates -> roll, pitch (rad) of R_wc = Rz Ry(pitch) Rx(roll)."""
    u = up_cam / np.linalg.norm(up_cam, axis=-1, keepdims=True)
    pitch = -np.arcsin(np.clip(u[..., 0], -1.0, 1.0))
    roll = np.arctan2(u[..., 1], u[..., 2])
    return roll, pitch


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(N, 4) quaternions (w, x, y, z) -> (N, 3, 3) rotation matrices (normalised first)."""
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def euler_from_R_wc(R: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(N, 3, 3) R_wc -> roll, pitch, yaw with R_wc = Rz(yaw) Ry(pitch) Rx(roll)."""
    pitch = -np.arcsin(np.clip(R[..., 2, 0], -1.0, 1.0))
    roll = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    yaw = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    return roll, pitch, yaw


def rz(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _bracket(t_src, t_dst, max_gap_s):
    """Neighbour indices lo, hi of every t_dst in t_src, the weight a of hi, and ok (inside the
    samples, neighbours at most max_gap_s apart)."""
    t_src = np.asarray(t_src, float)
    j = np.searchsorted(t_src, t_dst)
    lo, hi = np.clip(j - 1, 0, len(t_src) - 1), np.clip(j, 0, len(t_src) - 1)
    lo = np.where(t_src[hi] == t_dst, hi, lo)
    ok = (t_dst >= t_src[0]) & (t_dst <= t_src[-1]) & (t_src[hi] - t_src[lo] <= max_gap_s)
    span = np.where(t_src[hi] > t_src[lo], t_src[hi] - t_src[lo], 1.0)
    return lo, hi, np.clip((t_dst - t_src[lo]) / span, 0.0, 1.0), ok


def interpolate(t_src, values, t_dst, max_gap_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Linear interpolation of (N, k) samples at t_dst; ok (M,) is False where t_dst is outside
    the samples or its neighbours are more than max_gap_s apart."""
    values = np.asarray(values, float)
    lo, hi, a, ok = _bracket(t_src, t_dst, max_gap_s)
    return (1 - a)[:, None] * values[lo] + a[:, None] * values[hi], ok


def window_mean(t_src, values, t_dst, half_width_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Mean of the samples within +-half_width_s of each t_dst (a low-pass for accelerometers:
    the hand's own accelerations average out, gravity stays); ok False where there are none."""
    t_src = np.asarray(t_src, float)
    values = np.asarray(values, float)
    csum = np.concatenate([np.zeros((1, values.shape[1])), np.cumsum(values, 0)])
    a = np.searchsorted(t_src, t_dst - half_width_s, "left")
    b = np.searchsorted(t_src, t_dst + half_width_s, "right")
    n = b - a
    out = (csum[b] - csum[a]) / np.maximum(n, 1)[:, None]
    return out, n > 0


def slerp(t_src, q, t_dst, max_gap_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Quaternions (N, 4) (w, x, y, z) at t_dst by spherical interpolation (signs made continuous)."""
    q = np.asarray(q, float) / np.linalg.norm(q, axis=-1, keepdims=True)
    q = q.copy()
    for k in range(1, len(q)):  # q and -q are one rotation: keep neighbours on one hemisphere
        if q[k] @ q[k - 1] < 0:
            q[k] = -q[k]
    lo, hi, a, ok = _bracket(t_src, t_dst, max_gap_s)
    q0, q1 = q[lo], q[hi]
    dot = np.clip(np.sum(q0 * q1, -1), -1.0, 1.0)
    om = np.arccos(dot)
    so = np.sin(om)
    small = so < 1e-9
    w0 = np.where(small, 1 - a, np.sin((1 - a) * om) / np.where(small, 1, so))
    w1 = np.where(small, a, np.sin(a * om) / np.where(small, 1, so))
    out = w0[:, None] * q0 + w1[:, None] * q1
    return out / np.linalg.norm(out, axis=-1, keepdims=True), ok

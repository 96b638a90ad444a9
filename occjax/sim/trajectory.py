"""Camera trajectories (one pose per frame) and IMU readings.

A :class:`Trajectory` holds per-frame arrays: camera centre (world, m) and attitude roll, pitch,
yaw (rad) in the convention of :mod:`occjax.geometry` (``R_wc = Rz(yaw) Ry(pitch) Rx(roll)``, zero
= looking straight up). Between the samples the camera moves at constant velocity and angular
velocity (:meth:`Trajectory.pose_at`, for scenarios with motion during the read-out).
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from occjax.sim.optics import Pose, attitude_R_wc


@dataclasses.dataclass
class Trajectory:
    position_m: np.ndarray  # (N, 3)
    roll: np.ndarray  # (N,)
    pitch: np.ndarray
    yaw: np.ndarray

    def __post_init__(self):
        self.position_m = np.asarray(self.position_m, dtype=np.float64).reshape(-1, 3)
        n = len(self.position_m)
        self.roll, self.pitch, self.yaw = (
            np.broadcast_to(np.asarray(a, dtype=np.float64), (n,)).copy() for a in (self.roll, self.pitch, self.yaw)
        )

    def __len__(self) -> int:
        return len(self.position_m)

    def pose(self, i: int) -> Pose:
        return Pose(tuple(self.position_m[i]), float(self.roll[i]), float(self.pitch[i]), float(self.yaw[i]))

    def pose_at(self, t: float, fps: float) -> Pose:
        """Pose at camera time t between the frame samples at i / fps: the position linearly, the
        attitude along the geodesic (constant angular velocity between samples: a rigid body's
        motion, not a straight line in roll/pitch/yaw). Before the first sample the camera is at
        it; after the last one it goes on with the last interval's motion (the last frame's read-out
        ends after its sample)."""
        x = max(float(t) * fps, 0.0)
        i = min(int(np.floor(x)), len(self) - 2) if len(self) > 1 else 0
        a = x - i if len(self) > 1 else 0.0
        j = min(i + 1, len(self) - 1)
        pos = tuple((1 - a) * self.position_m[i] + a * self.position_m[j])
        Ri, Rj = (attitude_R_wc(self.roll[k], self.pitch[k], self.yaw[k]) for k in (i, j))
        rvec, _ = cv2.Rodrigues(Ri.T @ Rj)
        Ra, _ = cv2.Rodrigues(a * rvec)
        R = Ri @ Ra
        pitch = float(np.arcsin(np.clip(-R[2, 0], -1.0, 1.0)))
        return Pose(pos, float(np.arctan2(R[2, 1], R[2, 2])), pitch, float(np.arctan2(R[1, 0], R[0, 0])))


def _ar1(n: int, std: float, corr_frames: float, rng: np.random.Generator) -> np.ndarray:
    """Stationary AR(1) sequence (n,) with the given std and correlation length in frames."""
    if std <= 0 or n == 0:
        return np.zeros(n)
    a = float(np.exp(-1.0 / max(corr_frames, 1e-9)))
    e = rng.normal(0.0, std * np.sqrt(1 - a * a), n)
    e[0] = rng.normal(0.0, std)
    out = np.empty(n)
    acc = 0.0
    for i in range(n):  # scalar recursion; 10k frames take milliseconds
        acc = e[0] if i == 0 else a * acc + e[i]
        out[i] = acc
    return out


def static(n, position_m, roll=0.0, pitch=0.0, yaw=0.0, tremor_rad=0.0, rng=None) -> Trajectory:
    """Camera held at one pose; optional hand tremor (smooth AR(1) attitude jitter, rad std)."""
    rng = rng if rng is not None else np.random.default_rng(0)
    pos = np.broadcast_to(np.asarray(position_m, dtype=np.float64), (n, 3))
    jr, jp, jy = (_ar1(n, tremor_rad, 10.0, rng) for _ in range(3))
    return Trajectory(pos, roll + jr, pitch + jp, yaw + jy)


def grid(n, positions_m, attitudes=None, hold: int | None = None, tremor_rad=0.0, rng=None) -> Trajectory:
    """Visit ``positions_m`` (K, 3) in order, ``hold`` frames each (default n // K), cycling.

    attitudes: (K, 3) roll, pitch, yaw per position (default level)."""
    rng = rng if rng is not None else np.random.default_rng(0)
    P = np.asarray(positions_m, dtype=np.float64).reshape(-1, 3)
    K = len(P)
    A = np.zeros((K, 3)) if attitudes is None else np.asarray(attitudes, dtype=np.float64).reshape(K, 3)
    hold = max(1, n // K) if hold is None else int(hold)
    idx = (np.arange(n) // hold) % K
    jr, jp, jy = (_ar1(n, tremor_rad, 10.0, rng) for _ in range(3))
    return Trajectory(P[idx], A[idx, 0] + jr, A[idx, 1] + jp, A[idx, 2] + jy)


def walk(n, fps, bounds_xy, z_m, speed_mps=0.5, tilt_std_rad=0.05, rng=None, max_turn_dps=60.0) -> Trajectory:
    """Random walk inside the box ``bounds_xy = ((x0, x1), (y0, y1))`` at height ``z_m``.

    The velocity is an Ornstein-Uhlenbeck process (rms ``speed_mps``, 2 s correlation) reflected at
    the walls; yaw turns towards the heading at up to ``max_turn_dps``; roll/pitch wobble with
    ``tilt_std_rad``."""
    rng = rng if rng is not None else np.random.default_rng(0)
    (x0, x1), (y0, y1) = bounds_xy
    dt = 1.0 / fps
    vel = np.stack([_ar1(n, speed_mps / np.sqrt(2), 2.0 * fps, rng) for _ in range(2)], -1)
    pos = np.empty((n, 3))
    p = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
    sign = np.ones(2)
    lo, hi = np.array([x0, y0]), np.array([x1, y1])
    for i in range(n):
        pos[i, :2] = p
        p = p + sign * vel[i] * dt
        for d in range(2):
            if p[d] < lo[d] or p[d] > hi[d]:
                sign[d] = -sign[d]
                p[d] = np.clip(p[d], lo[d], hi[d])
    pos[:, 2] = z_m
    v = np.gradient(pos[:, :2], axis=0) if n > 1 else np.zeros((n, 2))
    heading = np.arctan2(v[:, 1], v[:, 0] + 1e-12)
    yaw = np.empty(n)  # turns towards the heading at most max_turn_dps (no spinning on the spot)
    step = np.deg2rad(max_turn_dps) / fps
    acc = heading[0] if n else 0.0
    for i in range(n):
        acc += float(np.clip((heading[i] - acc + np.pi) % (2 * np.pi) - np.pi, -step, step))
        yaw[i] = acc
    return Trajectory(pos, _ar1(n, tilt_std_rad, fps, rng), _ar1(n, tilt_std_rad, fps, rng), yaw)


def calibration(n, hold, center_m, spread_m, tilt_max_rad, rng=None) -> Trajectory:
    """Static poses held ``hold`` frames each: positions uniform in ``center_m +- spread_m`` and
    roll/pitch uniform in +-tilt_max_rad (yaw uniform in +-pi)."""
    rng = rng if rng is not None else np.random.default_rng(0)
    K = int(np.ceil(n / hold))
    c, s = np.asarray(center_m, dtype=np.float64), np.asarray(spread_m, dtype=np.float64)
    P = c + rng.uniform(-1, 1, (K, 3)) * s
    A = np.stack(
        [
            rng.uniform(-tilt_max_rad, tilt_max_rad, K),
            rng.uniform(-tilt_max_rad, tilt_max_rad, K),
            rng.uniform(-np.pi, np.pi, K),
        ],
        -1,
    )
    idx = np.arange(n) // hold
    return Trajectory(P[idx], A[idx, 0], A[idx, 1], A[idx, 2])


def look_at(position_m, target_m) -> tuple:
    """(roll, pitch, yaw) of an upright photo from ``position_m`` towards ``target_m``: the optical
    axis on the target and the image's v axis (camera y) pointing down in the world, as when a phone
    is held upright. The target must not be straight above or below."""
    d = np.asarray(target_m, dtype=np.float64) - np.asarray(position_m, dtype=np.float64)
    z = d / np.linalg.norm(d)
    down = np.array([0.0, 0.0, -1.0])
    y = down - (down @ z) * z
    if np.linalg.norm(y) < 1e-6:
        raise ValueError("look_at: the target is straight above or below the camera")
    y /= np.linalg.norm(y)
    R_wc = np.stack([np.cross(y, z), y, z], -1)  # columns: camera x, y, z in the world
    pitch = float(np.arcsin(np.clip(-R_wc[2, 0], -1.0, 1.0)))
    return float(np.arctan2(R_wc[2, 1], R_wc[2, 2])), pitch, float(np.arctan2(R_wc[1, 0], R_wc[0, 0]))


def photo_series(n, positions_m, target_m, aim_jitter_rad=0.0, rng=None) -> Trajectory:
    """One upright photo per position (cycling through ``positions_m``), each aimed at ``target_m``
    with a random aiming error (roll, pitch, yaw each normal with ``aim_jitter_rad`` std)."""
    rng = rng if rng is not None else np.random.default_rng(0)
    P = np.asarray(positions_m, dtype=np.float64).reshape(-1, 3)
    pos = P[np.arange(n) % len(P)]
    att = np.array([look_at(p, target_m) for p in pos]).reshape(n, 3)
    att = att + rng.normal(0.0, aim_jitter_rad, (n, 3))
    return Trajectory(pos, att[:, 0], att[:, 1], att[:, 2])


@dataclasses.dataclass(frozen=True)
class ImuModel:
    """Attitude sensor: reading = truth + bias (drawn once per recording) + white noise (rad)."""

    noise_rad: float = np.deg2rad(0.3)
    bias_std_rad: float = np.deg2rad(0.5)
    yaw_noise_rad: float = np.deg2rad(1.0)
    yaw_bias_std_rad: float = np.deg2rad(5.0)

    def readings(self, traj: Trajectory, fps: float, rng: np.random.Generator):
        """(imu columns dict, biases dict): frame, t_s, roll_rad, pitch_rad, yaw_rad (wrapped to +-pi)."""
        n = len(traj)
        b = {
            "roll": float(rng.normal(0, self.bias_std_rad)),
            "pitch": float(rng.normal(0, self.bias_std_rad)),
            "yaw": float(rng.normal(0, self.yaw_bias_std_rad)),
        }
        roll = traj.roll + b["roll"] + rng.normal(0, self.noise_rad, n)
        pitch = traj.pitch + b["pitch"] + rng.normal(0, self.noise_rad, n)
        yaw = traj.yaw + b["yaw"] + rng.normal(0, self.yaw_noise_rad, n)
        yaw = (yaw + np.pi) % (2 * np.pi) - np.pi
        cols = {"frame": np.arange(n), "t_s": np.arange(n) / fps, "roll_rad": roll, "pitch_rad": pitch, "yaw_rad": yaw}
        return cols, b

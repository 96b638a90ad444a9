"""Associate LED regions across frames: constant-velocity prediction, gated nearest neighbour.

The gate scales with the LED's image radius (a hand-held camera moves the image by a fraction of
the LED size per frame at 20 fps) with a floor in pixels. Assignment is greedy on the distance
matrix (each step takes the globally closest remaining pair), which equals the optimal assignment
whenever the gates do not overlap, the common case for LEDs several radii apart.
"""

from __future__ import annotations

import numpy as np


class Tracker:
    """Online tracker. ``update(frame_index, centres (N, 2), radii (N,)) -> track ids (N,)``."""

    def __init__(self, gate_radii: float = 1.5, gate_min_px: float = 8.0, max_gap: int = 10):
        self.gate_radii = gate_radii
        self.gate_min_px = gate_min_px
        self.max_gap = max_gap
        self.pos = np.zeros((0, 2))
        self.vel = np.zeros((0, 2))
        self.rad = np.zeros(0)
        self.last = np.zeros(0, np.int64)
        self.ids = np.zeros(0, np.int64)
        self.next_id = 0

    def update(self, frame: int, centres, radii) -> np.ndarray:
        c = np.asarray(centres, np.float64).reshape(-1, 2)
        r = np.asarray(radii, np.float64).reshape(-1)
        out = np.full(len(c), -1, np.int64)
        alive = frame - self.last <= self.max_gap
        self.pos, self.vel, self.rad, self.last, self.ids = (
            a[alive] for a in (self.pos, self.vel, self.rad, self.last, self.ids)
        )
        if len(self.ids) and len(c):
            dt = (frame - self.last)[:, None]
            pred = self.pos + self.vel * dt
            D = np.linalg.norm(pred[:, None, :] - c[None, :, :], axis=-1)  # (T, N)
            gate = np.maximum(self.gate_radii * np.maximum(self.rad[:, None], r[None, :]), self.gate_min_px) * np.sqrt(
                dt
            )
            D = np.where(D <= gate, D, np.inf)
            order = np.argsort(D, axis=None)
            ti, ni = np.unravel_index(order, D.shape)
            ok = np.isfinite(D[ti, ni])
            used_t = np.zeros(len(self.ids), bool)
            used_n = np.zeros(len(c), bool)
            for t, n in zip(ti[ok], ni[ok], strict=True):
                if used_t[t] or used_n[n]:
                    continue
                used_t[t] = used_n[n] = True
                out[n] = self.ids[t]
                gap = frame - self.last[t]
                new_vel = (c[n] - self.pos[t]) / gap
                self.vel[t] = 0.5 * self.vel[t] + 0.5 * new_vel if self.last[t] != frame else self.vel[t]
                self.pos[t] = c[n]
                self.rad[t] = r[n]
                self.last[t] = frame
        new = out < 0
        k = int(new.sum())
        if k:
            nid = np.arange(self.next_id, self.next_id + k)
            self.next_id += k
            out[new] = nid
            self.pos = np.concatenate([self.pos, c[new]])
            self.vel = np.concatenate([self.vel, np.zeros((k, 2))])
            self.rad = np.concatenate([self.rad, r[new]])
            self.last = np.concatenate([self.last, np.full(k, frame, np.int64)])
            self.ids = np.concatenate([self.ids, nid])
        return out

"""Associate LED regions across frames under camera motion.

A moving camera moves every LED image together: a hand-held walk turns the camera by a few degrees
per frame (tens of pixels), far more than the LEDs move relative to each other. The tracker
therefore estimates the frame's common image motion first and associates afterwards:

1. Prior: every live track predicts ``q = p + alpha v`` (last position, last per-frame
   displacement ``v`` damped by ``alpha = 0.5``: attitude wobble is close to a random walk, for
   which the undamped constant-velocity prediction is worse than none).
2. Motion hypotheses: the identity and one translation per (recent track, region) pair within the
   search radius ``max(search_radii r, search_min_px) sqrt(dt)``. Each is scored by its loose
   inliers (``<= loose_radii r`` after the translation), then refined to a similarity
   ``z' = a z + b`` (complex ``a``: scale and rotation about the image axis, fitted to the
   inliers by least squares; 2 inliers determine it) and re-scored with the tight gate.
   Score = inliers - misses, a *miss* being a recently seen track the hypothesis puts wholly
   inside the image where no region is found.
3. A hypothesis (scale change <= ``max_scale_change``, rotation <= ``max_rotation_rad`` per
   frame) is accepted if it has at least twice as many inliers as misses, or one inlier with one
   miss when that match needs little motion (``<= loose_radii r``) and no unexplained region
   lies deep inside the image (an LED cannot enter the view there). If the best one leaves >= 2
   misses (or as many misses as inliers) the frame is a *cut* (pose jump, a capture of another
   scene): no region continues a track and the old tracks end, so a track never continues
   across a jump with another LED. Hypotheses are tried smallest motion first; the search stops
   once every region is explained closely with no miss.
4. Association under the accepted motion: cost = distance / gate, gate = ``max(gate_radii r,
   gate_min_px) sqrt(gap)`` (the prediction's uncertainty grows with the frames since the track
   was last seen), capped below half the distance to the nearest other region (an LED grid never
   aliases by one pitch), radius ratio within ``max_radius_ratio``; greedy on the cost (globally
   smallest first), which equals the optimal assignment when gates do not overlap (guaranteed by
   the cap).

Unmatched tracks are carried along with the frame's motion (so an LED that leaves the view for a
while is found again where the common motion put it); they die after ``max_gap`` frames, or after
``max_missed`` frames in which they were predicted wholly inside the image but not found.
``Tracker.motion`` records each frame's estimate (inliers, misses, scale, rotation, shift, cut).
"""

from __future__ import annotations

import math

import numpy as np


def fit_similarity(src, dst, w=None):
    """Least-squares similarity ``dst ~ a src + b`` in complex form. src, dst: (K, 2) px.

    Returns (a complex, b complex); K = 1 gives the translation, K = 0 the identity."""
    s = np.asarray(src, np.float64).reshape(-1, 2)
    d = np.asarray(dst, np.float64).reshape(-1, 2)
    zs, zd = s[:, 0] + 1j * s[:, 1], d[:, 0] + 1j * d[:, 1]
    if len(zs) == 0:
        return 1.0 + 0j, 0j
    # (the ufuncs' reductions directly: np.sum's dispatch is most of the cost at a few points)
    w = np.ones(len(zs)) if w is None else np.asarray(w, np.float64)
    sw = _sum(w)
    ms, md = _sum(w * zs) / sw, _sum(w * zd) / sw
    den = _sum(w * np.abs(zs - ms) ** 2)
    a = _sum(w * np.conj(zs - ms) * (zd - md)) / den if len(zs) >= 2 and den > 1e-9 else 1.0 + 0j
    return complex(a), complex(md - a * ms)


_sum = np.add.reduce  # (= np.sum of a 1-D array)


def _norm2(d):
    """``np.linalg.norm(d, axis=-1)`` of a real array (its arithmetic: sqrt of the sum of squares)."""
    return np.sqrt(_sum(d * d, axis=-1))


def apply_similarity(a: complex, b: complex, pts) -> np.ndarray:
    """(K, 2) -> (K, 2): ``a z + b``."""
    p = np.asarray(pts, np.float64).reshape(-1, 2)
    z = a * (p[:, 0] + 1j * p[:, 1]) + b
    out = np.empty((len(z), 2))
    out[:, 0], out[:, 1] = z.real, z.imag
    return out


def greedy_assign(cost) -> list[tuple[int, int]]:
    """One-to-one pairs (row, col) taking the globally smallest finite cost first."""
    C = np.asarray(cost, np.float64)
    if C.size == 0:
        return []
    order = np.argsort(C, axis=None)
    ti, ni = np.unravel_index(order, C.shape)
    ok = np.isfinite(C[ti, ni])
    used_t = np.zeros(C.shape[0], bool)
    used_n = np.zeros(C.shape[1], bool)
    pairs = []
    for t, n in zip(ti[ok], ni[ok], strict=True):
        if used_t[t] or used_n[n]:
            continue
        used_t[t] = used_n[n] = True
        pairs.append((int(t), int(n)))
    return pairs


class Tracker:
    """Online tracker. ``update(frame_index, centres (N, 2) px, radii (N,) px, image_size=(W, H))
    -> track ids (N,)``. Without ``image_size`` misses are not counted (no cut detection from
    missing LEDs; a jump is then only refused by the gates)."""

    def __init__(
        self,
        gate_radii: float = 0.6,
        gate_min_px: float = 8.0,
        loose_radii: float = 1.25,
        search_radii: float = 2.5,
        search_min_px: float = 30.0,
        alpha: float = 0.5,
        max_gap: int = 80,
        max_missed: int = 3,
        max_radius_ratio: float = 1.2,
        max_scale_change: float = 0.04,
        max_rotation_rad: float = math.radians(10.0),
    ):
        self.gate_radii = gate_radii
        self.gate_min_px = gate_min_px
        self.loose_radii = loose_radii
        self.search_radii = search_radii
        self.search_min_px = search_min_px
        self.alpha = alpha
        self.max_gap = max_gap
        self.max_missed = max_missed
        self.max_radius_ratio = max_radius_ratio
        self.max_scale_change = max_scale_change
        self.max_rotation_rad = max_rotation_rad
        self.pos = np.zeros((0, 2))  # position in the last processed frame's image (px)
        self.vel = np.zeros((0, 2))  # last per-frame displacement (px / frame)
        self.rad = np.zeros(0)
        self.last = np.zeros(0, np.int64)  # frame last seen
        self.missed = np.zeros(0, np.int64)  # consecutive frames predicted inside but not found
        self.ids = np.zeros(0, np.int64)
        self.next_id = 0
        self.frame = None  # last processed frame index
        self.motion: list[dict] = []

    # -- helpers -------------------------------------------------------------------------------
    def _gate(self, r, gap):
        return np.maximum(self.gate_radii * r, self.gate_min_px) * np.sqrt(np.maximum(gap, 1))

    def _inside(self, P, margin, image_size):
        if image_size is None:
            return np.zeros(len(P), bool)
        W, H = image_size
        return (P[:, 0] >= margin) & (P[:, 0] <= W - 1 - margin) & (P[:, 1] >= margin) & (P[:, 1] <= H - 1 - margin)

    def _score(self, a, b, q, c, r, gate, cap, recent, image_size, radius_ok, loose=False):
        """Predictions under ``a q + b``, one-to-one matches inside the gate, inliers, misses."""
        P = apply_similarity(a, b, q)
        D = _norm2(P[:, None, :] - c[None, :, :])  # (T, N)
        g = (self.loose_radii * self.rad)[:, None] if loose else gate[:, None]
        g = np.minimum(g, cap[None, :])
        cost = np.where((D <= g) & radius_ok, D / g, np.inf)
        pairs = greedy_assign(cost)
        matched = np.zeros(len(q), bool)
        for t, _ in pairs:
            matched[t] = True
        miss = recent & ~matched & self._inside(P, self.rad + gate, image_size)
        res = float(sum(cost[t, n] for t, n in pairs))
        return pairs, P, int(len(pairs)), int(miss.sum()), res

    def _plausible(self, a: complex) -> bool:
        return abs(math.log(max(abs(a), 1e-9))) <= self.max_scale_change and abs(math.atan2(a.imag, a.real)) <= (
            self.max_rotation_rad
        )

    # -- main ----------------------------------------------------------------------------------
    def update(self, frame: int, centres, radii, image_size=None) -> np.ndarray:
        c = np.asarray(centres, np.float64).reshape(-1, 2)
        r = np.asarray(radii, np.float64).reshape(-1)
        out = np.full(len(c), -1, np.int64)
        dt = 1 if self.frame is None else max(int(frame) - int(self.frame), 1)
        keep = (frame - self.last <= self.max_gap) & (self.missed < self.max_missed)
        self.pos, self.vel, self.rad, self.last, self.missed, self.ids = (
            x[keep] for x in (self.pos, self.vel, self.rad, self.last, self.missed, self.ids)
        )
        T, N = len(self.ids), len(c)
        info = {"frame": int(frame), "tracks": T, "regions": N, "inliers": 0, "misses": 0, "cut": False}
        a, b = 1.0 + 0j, 0j
        q = self.pos + self.alpha * self.vel * dt
        if T:
            gap = frame - self.last
            gate = self._gate(self.rad, gap)
            recent = gap <= dt + 1
            if N >= 2:
                dn = _norm2(c[:, None] - c[None]) + np.diag(np.full(N, np.inf))
                cap = np.maximum(0.45 * dn.min(axis=1), self.gate_min_px)
            else:
                cap = np.full(N, np.inf)
            ratio = self.rad[:, None] / np.maximum(r[None, :], 1e-9)
            radius_ok = (ratio <= self.max_radius_ratio) & (ratio >= 1 / self.max_radius_ratio)
            best = None
            if N:
                search = np.maximum(self.search_radii * self.rad, self.search_min_px) * math.sqrt(dt)
                D0 = _norm2(q[:, None, :] - c[None, :, :])
                ti, ni = np.nonzero((D0 <= search[:, None]) & radius_ok & recent[:, None])
                cand = np.concatenate([[0j], (c[ni, 0] - q[ti, 0]) + 1j * (c[ni, 1] - q[ti, 1])])
                cand = cand[np.argsort(np.abs(cand), kind="stable")]  # smallest motion first
                tried: list[complex] = []
                for s in cand:
                    if any(abs(s - u) < 0.25 * self.gate_min_px for u in tried):
                        continue  # the same motion as one already scored
                    tried.append(s)
                    if best is not None and best[4] >= N and best[5] == 0 and -best[0][2] < 0.25 * N:
                        break  # every region explained closely, nothing missing
                    pairs, _, n_in, _, _ = self._score(
                        1.0 + 0j, s, q, c, r, gate, cap, recent, image_size, radius_ok, True
                    )
                    if n_in == 0:
                        continue
                    ta, na = zip(*pairs, strict=True)
                    ha, hb = fit_similarity(q[list(ta)], c[list(na)])
                    if not self._plausible(ha):
                        ha, hb = fit_similarity(q[list(ta[:1])], c[list(na[:1])])
                    pairs, P, n_in, n_miss, res = self._score(ha, hb, q, c, r, gate, cap, recent, image_size, radius_ok)
                    if n_in == 0:
                        continue
                    # refit on the tight inliers
                    ta, na = zip(*pairs, strict=True)
                    ha2, hb2 = fit_similarity(q[list(ta)], c[list(na)])
                    if self._plausible(ha2):
                        p2 = self._score(ha2, hb2, q, c, r, gate, cap, recent, image_size, radius_ok)
                        if (p2[2] - p2[3], -p2[4]) >= (n_in - n_miss, -res):
                            ha, hb = ha2, hb2
                            pairs, P, n_in, n_miss, res = p2
                    key = (n_in - n_miss, n_in, -res)
                    if best is None or key > best[0]:
                        best = (key, ha, hb, pairs, n_in, n_miss)
            accepted = False
            if best is not None:
                _, ha, hb, pairs, n_in, n_miss = best
                # a region deep inside the image that no track explains: an LED cannot enter there
                unexplained = np.ones(N, bool)
                unexplained[[n for _, n in pairs]] = False
                deep = unexplained & self._inside(
                    c, r + np.maximum(self.search_radii * r, self.search_min_px), image_size
                )
                t1, n1 = pairs[0]
                near = np.linalg.norm(c[n1] - q[t1]) <= self.loose_radii * self.rad[t1]  # little motion needed
                accepted = n_in >= 2 * n_miss or (n_in == 1 and n_miss == 1 and near and not deep.any())
                info.update(inliers=n_in, misses=n_miss)
            if accepted:
                a, b = ha, hb
                prev = self.pos.copy()
                for t, n in pairs:
                    out[n] = self.ids[t]
                    self.vel[t] = (c[n] - prev[t]) / max(int(frame - self.last[t]), 1)
                    self.pos[t] = c[n]
                    self.rad[t] = r[n]
                    self.last[t] = frame
                    self.missed[t] = 0
                info.update(scale=abs(a), rotation_rad=math.atan2(a.imag, a.real), shift_px=[b.real, b.imag])
            elif N:
                # a cut: the best motion leaves recent tracks unexplained inside the image, or no
                # region is near any prediction while >= 2 recent tracks should be in view
                inside0 = recent & self._inside(q, self.rad + gate, image_size)
                info["cut"] = bool(best[5] >= 2 or best[5] >= best[4]) if best is not None else bool(inside0.sum() >= 2)
            # carry unmatched tracks along with the frame's motion
            un = frame != self.last
            if np.any(un):
                Pn = apply_similarity(a, b, q[un])
                self.vel[un] = (Pn - self.pos[un]) / dt
                self.pos[un] = Pn
                inside = self._inside(Pn, self.rad[un] + gate[un], image_size)
                self.missed[un] = np.where(inside, self.missed[un] + 1, self.missed[un])
                if info["cut"]:  # the scene jumped: unmatched tracks cannot be found again
                    self.missed[un] = self.max_missed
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
            self.missed = np.concatenate([self.missed, np.zeros(k, np.int64)])
            self.ids = np.concatenate([self.ids, nid])
        self.frame = int(frame)
        self.motion.append(info)
        return out

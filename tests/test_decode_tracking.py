"""Tracker under camera motion: common image motion, cuts at pose jumps, re-acquisition.

Truth comes from the simulator's geometry (``Simulation.led_truth_rows``: projected LED centres,
no pixels) or from a synthetic LED grid moved by known similarities; one test renders and decodes
a short walk end to end and checks every reported ID against ``truth_leds``.
"""

from __future__ import annotations

import collections
import math
import warnings

import numpy as np
import pytest

from occjax.decode.tracking import Tracker, apply_similarity, fit_similarity, greedy_assign
from occjax.sim import Simulation


def _truth_frames(scenario, n, seed):
    sim = Simulation(scenario, n_frames=n, seed=seed)
    F = collections.defaultdict(list)
    for row in sim.led_truth_rows():
        if row["visible"] and not row["cut_by_border"] and row["kind"] == "occ":
            F[row["frame"]].append((row["u_px"], row["v_px"], row["semi_major_px"], row["led_index"]))
    return sim, F


def _run(tracker, F, n, size, rng, miss=0.03, noise_px=0.2):
    """Feed detections (truth + noise, random misses); returns track -> set of LEDs and breaks."""
    tracks = collections.defaultdict(set)
    obs = collections.defaultdict(list)
    for f in range(n):
        L = [x for x in F.get(f, []) if rng.uniform() > miss]
        c = np.array([x[:2] for x in L]).reshape(-1, 2) + rng.normal(0, noise_px, (len(L), 2))
        ids = tracker.update(f, c, np.array([x[2] for x in L]), image_size=size)
        for x, t in zip(L, ids, strict=True):
            tracks[int(t)].add(x[3])
            obs[x[3]].append((f, int(t)))
    gaps = [f1 - f0 for o in obs.values() for (f0, t0), (f1, t1) in zip(o, o[1:], strict=False) if t0 != t1]
    return tracks, gaps


class _NearestNeighbour:
    """The previous tracker (zero-velocity nearest neighbour, gate 1.5 r): the baseline."""

    def __init__(self):
        self.pos, self.ids, self.next = np.zeros((0, 2)), [], 0

    def update(self, frame, c, r, image_size=None):
        D = np.linalg.norm(self.pos[:, None] - c[None], axis=-1) if len(self.pos) else np.zeros((0, len(c)))
        cost = np.where(D <= 1.5 * r[None, :], D, np.inf)
        out = [-1] * len(c)
        for t, n in greedy_assign(cost):
            out[n] = self.ids[t]
        for n in range(len(c)):
            if out[n] < 0:
                out[n], self.next = self.next, self.next + 1
        self.pos, self.ids = c.copy(), out
        return np.array(out)


@pytest.mark.parametrize("seed", [0, 1])
def test_walk_tracks_never_mix_and_rarely_break(seed):
    n = 120
    sim, F = _truth_frames("paper-walk", n, seed)
    size = (sim.camera.width, sim.camera.height)
    tracks, gaps = _run(Tracker(), F, n, size, np.random.default_rng(seed))
    assert all(len(v) == 1 for v in tracks.values()), "a track holds two LEDs"
    short = [g for g in gaps if g <= 3]  # the LED was seen again within 3 frames but got a new track
    _, base_gaps = _run(_NearestNeighbour(), F, n, size, np.random.default_rng(seed))
    assert len(short) <= 4  # measured 4 and 1 (seeds 0, 1); nearest neighbour: 19 and 9
    assert 2 * len(short) < len([g for g in base_gaps if g <= 3])


@pytest.mark.parametrize("seed", [3, 4])
def test_calibration_pose_jumps_split_tracks(seed):
    n, hold = 150, 30
    sim, F = _truth_frames("calibration", n, seed)
    tracks, _ = _run(Tracker(), F, n, (sim.camera.width, sim.camera.height), np.random.default_rng(seed))
    frames_of = collections.defaultdict(set)
    tr = Tracker()
    rng = np.random.default_rng(seed)
    for f in range(n):
        L = [x for x in F.get(f, []) if rng.uniform() > 0.03]
        c = np.array([x[:2] for x in L]).reshape(-1, 2)
        ids = tr.update(f, c, np.array([x[2] for x in L]), image_size=(sim.camera.width, sim.camera.height))
        for t in ids:
            frames_of[int(t)].add(f // hold)
    assert all(len(v) == 1 for v in tracks.values()), "a track continued with another LED"
    assert all(len(p) == 1 for p in frames_of.values()), "a track spans a pose jump"
    assert sum(m["cut"] for m in tr.motion) >= 1


def _grid(pitch=190.0, nx=5, ny=4, origin=(20.0, 20.0)):
    g = np.stack(np.meshgrid(np.arange(nx), np.arange(ny)), -1).reshape(-1, 2) * pitch + np.asarray(origin)
    return g


@pytest.mark.parametrize("shift_px,rot_deg", [(35.0, 0.0), (25.0, 4.0), (45.0, -3.0)])
def test_common_motion_on_a_grid_keeps_ids(shift_px, rot_deg):
    """A grid turned and shifted by several radii per frame (nearest neighbour alone would alias
    once the motion reaches half the pitch minus the gate); the tracker follows the common motion."""
    rng = np.random.default_rng(int(shift_px + 10 * rot_deg))
    W, H = 800, 600
    pts = _grid()
    tr = Tracker()
    label = {}
    a = math.cos(math.radians(rot_deg)) + 1j * math.sin(math.radians(rot_deg))
    centre = complex(W / 2, H / 2)
    direction = np.exp(1j * rng.uniform(0, 2 * np.pi, 40))
    for f in range(40):
        b = centre - a * centre + shift_px * direction[f]
        pts = apply_similarity(a, b, pts) if f else pts
        pts = pts + rng.normal(0, 0.3, pts.shape)
        inside = (pts[:, 0] > 30) & (pts[:, 0] < W - 31) & (pts[:, 1] > 30) & (pts[:, 1] < H - 31)
        keep = np.nonzero(inside & (rng.uniform(size=len(pts)) > 0.03))[0]
        ids = tr.update(f, pts[keep], np.full(len(keep), 27.0), image_size=(W, H))
        for k, t in zip(keep, ids, strict=True):
            assert label.setdefault(int(t), int(k)) == k, "track switched LED"
        if np.sum(inside) < 4:  # the random walk has carried the grid out of view
            break


@pytest.mark.parametrize("jump", [(95.0, 0.0), (80.0, 70.0), (-60.0, 110.0)])
def test_jump_between_grid_points_is_a_cut(jump):
    """A pose jump (beyond any per-frame motion, here about half the pitch) puts no LED near a
    track: the frame is a cut and every region starts a new track. (A jump by exactly one pitch
    is the grid's symmetry: only the LEDs at the edges could tell it from no motion.)"""
    W, H = 800, 600
    pts = _grid(origin=(100.0, 100.0))
    tr = Tracker()
    keep = lambda p: p[(p[:, 0] > 30) & (p[:, 0] < W - 31) & (p[:, 1] > 30) & (p[:, 1] < H - 31)]  # noqa: E731
    for f in range(5):
        first = tr.update(f, keep(pts), np.full(len(keep(pts)), 27.0), image_size=(W, H))
    jumped = keep(pts + np.array(jump))
    ids = tr.update(5, jumped, np.full(len(jumped), 27.0), image_size=(W, H))
    assert not set(ids) & set(first)
    assert tr.motion[-1]["cut"]


def test_led_leaving_and_reentering_is_reacquired():
    """A camera turn carries one LED out of view for 10 frames and back; the other LEDs' motion
    carries its track, which picks it up again."""
    W, H = 800, 600
    base = np.array([[300.0, 300.0], [450.0, 250.0], [400.0, 420.0], [700.0, 300.0]])
    tr = Tracker()
    seen = {}
    for f in range(40):
        dx = 180 * math.sin(math.pi * f / 39)
        p = base + np.array([dx, 5 * math.sin(f)])
        vis = np.nonzero(p[:, 0] < W - 40)[0]
        ids = tr.update(f, p[vis], np.full(len(vis), 27.0), image_size=(W, H))
        for k, t in zip(vis, ids, strict=True):
            seen.setdefault(int(k), set()).add(int(t))
    assert all(len(v) == 1 for v in seen.values()), seen


def test_similarity_fit_recovers_transform():
    rng = np.random.default_rng(3)
    src = rng.uniform(0, 800, (6, 2))
    a, b = 1.02 * np.exp(1j * 0.05), 12.0 - 7.0j
    ha, hb = fit_similarity(src, apply_similarity(a, b, src))
    assert abs(ha - a) < 1e-9 and abs(hb - b) < 1e-6
    assert greedy_assign(np.array([[1.0, 0.5], [0.4, np.inf]])) == [(1, 0), (0, 1)]


def test_rendered_walk_reports_no_wrong_id():
    """End to end: render 60 frames of the paper walk, decode, compare every ID with truth."""
    from occjax.decode import decode_recording

    sim = Simulation("paper-walk", n_frames=60, seed=2019)

    class Rec:
        scheme = "2fsook"
        line_code = sim.scenario.code
        leds = [{"id": led.led_id} for led in sim.scene.leds if led.kind == "occ"]
        fps = sim.camera.fps
        row_time_s = sim.camera.row_time_s
        readout_axis = sim.camera.readout_axis
        exposure_s = sim.camera.exposure_s
        n_frames = 60

        def iter_frames(self):
            return ((i, img) for i, img in enumerate(sim.frames()))

        def frame_names(self):
            return [str(i) for i in range(60)]

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = decode_recording(Rec())
    truth = collections.defaultdict(list)
    for row in sim.led_truth_rows():
        if row["visible"] and row["kind"] == "occ":
            truth[row["frame"]].append(row)
    n_ok = 0
    for fr in res.frames:
        for d in fr["leds"]:
            near = min(truth[fr["index"]], key=lambda t: math.dist((t["u_px"], t["v_px"]), d["center_px"]))
            assert math.dist((near["u_px"], near["v_px"]), d["center_px"]) < 3
            if d["id"] is not None:
                assert d["id"] == near["led_id"]
                n_ok += 1
    assert n_ok >= 100

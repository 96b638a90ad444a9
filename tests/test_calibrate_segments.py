"""Static segment splitting and per-segment pooling / ID voting."""

import numpy as np
import pytest

from occjax.calibrate.segments import attitude_motion_deg, image_motion_px, pool_segment, static_segments


def _holds(rng, n_poses=6, hold=8, noise_deg=0.3):
    att = np.repeat(rng.uniform(-0.4, 0.4, (n_poses, 3)), hold, 0)
    return att + np.radians(noise_deg) * rng.normal(size=att.shape)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_segments_from_imu_recover_holds(seed):
    rng = np.random.default_rng(seed)
    att = _holds(rng)
    segs = static_segments(attitude_motion_deg(att[:, 0], att[:, 1], att[:, 2]), min_frames=3)
    assert segs == [(8 * k, 8 * k + 8) for k in range(6)]


def test_segments_from_image_motion_and_min_length():
    rng = np.random.default_rng(3)
    base = rng.uniform(0, 800, (5, 2))
    pts = []
    for k in range(4):
        shift = rng.uniform(-100, 100, 2) * k
        pts += [base + shift + 0.2 * rng.normal(size=base.shape) for _ in range(6)]
    pts += [base + 300.0]  # a lone frame: shorter than min_frames
    segs = static_segments(None, image_motion_px(pts), min_frames=3)
    assert segs == [(0, 6), (6, 12), (12, 18), (18, 24)]
    pts[8] = np.zeros((0, 2))  # no LED in a frame breaks the segment there
    assert static_segments(None, image_motion_px(pts), min_frames=3)[1] == (9, 12)


def test_pool_segment_majority_vote_and_median():
    rng = np.random.default_rng(4)
    dets = []
    for k in range(7):
        ids = [5, 5, 5, 5, -1, 9, 5][k]
        dets.append(
            [
                (ids, 100 + 0.1 * rng.normal(), 200 + 0.1 * rng.normal()),
                (-1, 400.0, 50.0),
                (3 if k % 2 else 4, 600.0, 300.0),
            ]
        )
    out = sorted(pool_segment(dets), key=lambda p: p["u"])
    assert [p["id"] for p in out] == [5, -1, 4]  # 4 wins 4:3 ; unknown stays unknown
    assert out[0]["n"] == 7 and abs(out[0]["u"] - 100) < 0.1


def test_build_arrays_concatenates_recordings_with_different_maps(tmp_path):
    from occjax.calibrate.capture import build_arrays, read_points_csv

    a = dict(
        points=[[(1, 10.0, 20.0, 0.1), (2, 30.0, 40.0, 0.2)]],
        segments=[(0, 5)],
        leds={1: [0, 0, 3], 2: [1, 0, 3]},
        resolution=(800, 600),
        name="A",
        n_frames=5,
    )
    b = dict(
        points=[[(7, 1.0, 2.0, 0.3)], [(7, 3.0, 4.0, 0.3), (9, 5.0, 6.0, 0.3)]],
        segments=[(0, 3), (3, 6)],
        leds={7: [2, 2, 3], 8: [3, 2, 3], 9: [4, 2, 3]},
        resolution=(800, 600),
        name="B",
        n_frames=6,
    )
    arr = build_arrays([a, b])
    assert arr.uv.shape == (3, 3, 2) and arr.mask.sum() == 5 and arr.n_frames_total == 11
    assert arr.world[1, 0].tolist() == [2, 2, 3] and arr.world[0, 1].tolist() == [1, 0, 3]
    assert [p["recording"] for p in arr.poses] == ["A", "B", "B"]
    with pytest.raises(ValueError, match="different resolutions"):
        build_arrays([a, dict(b, resolution=(640, 480))])
    p = tmp_path / "pts.csv"
    p.write_text("frame,id,u_px,v_px\n0,3,1.5,2.5\n2,4,3,4\n")
    assert read_points_csv(p) == [[(3, 1.5, 2.5)], [], [(4, 3.0, 4.0)]]
    p.write_text("frame,u_px\n0,1\n")
    with pytest.raises(ValueError, match="pts.csv: expected a header"):
        read_points_csv(p)

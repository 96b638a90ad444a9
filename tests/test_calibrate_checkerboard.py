"""Checkerboard path (own renderer + OpenCV) vs the LED path on the same simulated camera."""

import cv2
import numpy as np
import pytest

import occjax  # noqa: F401
from occjax.calibrate.checkerboard import (
    board_corners,
    calibrate_checkerboard,
    find_corners,
    random_board_poses,
    render_checkerboard,
)
from occjax.calibrate.focal import calibrate_focal
from occjax.calibrate.identifiability import random_capture_set

CAM = dict(focal_px=650.0, cx=399.5, cy=299.5)


@pytest.fixture(scope="module")
def board_images():
    rng = np.random.default_rng(0)
    rv, tv = random_board_poses(rng, 8)
    imgs = [
        render_checkerboard(r, t, CAM["focal_px"], CAM["cx"], CAM["cy"], rng=rng) for r, t in zip(rv, tv, strict=True)
    ]
    return imgs, rv, tv


def test_rendered_corners_match_projection(board_images):
    """Renderer check: detected sub-pixel corners lie on cv2.projectPoints of the board."""
    imgs, rv, tv = board_images
    K = np.array([[CAM["focal_px"], 0, CAM["cx"]], [0, CAM["focal_px"], CAM["cy"]], [0, 0, 1.0]])
    c = find_corners(imgs[0])
    p = cv2.projectPoints(board_corners(), rv[0], tv[0], K, None)[0][:, 0]
    assert c is not None and np.sqrt(np.mean(np.sum((c - p) ** 2, 1))) < 0.15


def test_checkerboard_agrees_with_led_path(board_images):
    imgs, _, _ = board_images
    cb = calibrate_checkerboard(imgs)
    assert len(cb.views_used) == len(imgs) and cb.rms_px < 0.2
    assert 0 < cb.sigma_focal_px < 2
    rng = np.random.default_rng(1)
    cs = random_capture_set(rng, 20, 25, image_size=(800, 600), focal_px=CAM["focal_px"])
    led = calibrate_focal(
        cs["world"], cs["uv"] + rng.normal(0, 0.3, cs["uv"].shape), cs["mask"], 0.3, image_size=(800, 600)
    )
    combined = np.hypot(cb.sigma_focal_px, led.sigma_focal_px)
    assert abs(cb.focal_px - led.focal_px) < 3 * combined
    for f in (cb.focal_px, led.focal_px):
        assert abs(f / CAM["focal_px"] - 1) < 0.01


def test_checkerboard_missing_board_rejected():
    blank = np.full((600, 800), 128, np.uint8)
    with pytest.raises(ValueError, match="found in only 0"):
        calibrate_checkerboard([blank] * 3)

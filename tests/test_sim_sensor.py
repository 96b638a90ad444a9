"""Sensor noise, saturation and JPEG against closed-form statistics."""

import math

import numpy as np
import pytest

from occjax.sim import LED, CameraModel, Constant, Pose, Scene, SensorModel, render_frame
from occjax.sim.sensor import jpeg_roundtrip


@pytest.mark.parametrize("lam, gain, read", [(160.0, 0.05, 3.0), (2000.0, 0.1, 2.0), (40.0, 1.0, 0.0), (3.0, 2.0, 0.5)])
@pytest.mark.parametrize("table", [False, True])
def test_noise_statistics(lam, gain, read, table):
    s = SensorModel(gain_dn_per_e=gain, read_noise_e=read, full_well_e=1e9, black_level_dn=5.0, dark_current_e_per_s=0)
    e = np.full((400, 500), lam)
    img = s.digitise(e, 1e-3, np.random.default_rng(1), background_e=lam if table else None).astype(float)
    n = img.size
    mean_ref = gain * lam + 5.0
    var_ref = gain**2 * (lam + read**2) + 1 / 12  # Poisson + read noise, then rounding
    assert abs(img.mean() - mean_ref) < 5 * math.sqrt(var_ref / n) + 0.01
    assert abs(img.var() / var_ref - 1) < 0.05
    if gain == 1 and read == 0:  # integer DN: the histogram is the Poisson law itself, shifted by the black level
        k = np.arange(120)
        hist = np.bincount(img.astype(int).ravel(), minlength=256)[5 : 5 + len(k)] / n
        pois = np.exp(k * math.log(lam) - lam - np.array([math.lgamma(x + 1) for x in k]))
        assert np.all(np.abs(hist - pois) < 5 * np.sqrt(pois / n) + 2e-5)


def test_table_sampler_matches_direct_sampling():
    s = SensorModel()
    e = np.full((300, 300), 200.0)
    a = s.digitise(e, 1 / 8000, np.random.default_rng(2), background_e=200.0)
    b = s.digitise(e, 1 / 8000, np.random.default_rng(3))
    ha, hb = (np.bincount(x.ravel(), minlength=256) / x.size for x in (a, b))
    assert 0.5 * np.abs(ha - hb).sum() < 0.01  # total variation distance


def test_saturation_and_black_level():
    s = SensorModel(gain_dn_per_e=0.05, full_well_e=4000.0, black_level_dn=3.0)
    img = s.digitise(np.array([[0.0, 1e3, 1e5, 1e7]]), 1e-4, None, noise=False)
    assert img[0, 0] == 3 and img[0, 1] == 53 and img[0, 2] == 203 and img[0, 3] == 203  # full well at 4000 e-
    s2 = SensorModel(gain_dn_per_e=0.1, full_well_e=1e6)
    assert s2.digitise(np.array([[1e5]]), 1e-4, None, noise=False)[0, 0] == 255


def test_jpeg_option_compresses_but_keeps_the_picture():
    cam = CameraModel(800, 600, 650.0, 650.0, 399.5, 299.5, 1 / 24000, 1 / 8000, 20.0)
    from occjax.sim import FSOOK, Clock

    led = LED(0, 3, "occ", (0.0, 0.0, 2.0), 0.17, FSOOK(3, clock=Clock(0.0, -0.01)), 3.2e7)
    scene = Scene([led], 1.3e6)
    raw, _ = render_frame(scene, cam, Pose((0, 0, 0)), 0.0, np.random.default_rng(0), SensorModel())
    jpg, _ = render_frame(scene, cam, Pose((0, 0, 0)), 0.0, np.random.default_rng(0), SensorModel(jpeg_quality=60))
    assert raw.dtype == jpg.dtype == np.uint8 and raw.shape == jpg.shape
    assert not np.array_equal(raw, jpg)
    mse = np.mean((raw.astype(float) - jpg.astype(float)) ** 2)
    assert 10 * np.log10(255**2 / mse) > 30
    np.testing.assert_array_equal(jpeg_roundtrip(raw, 60), jpg)


def test_noise_switch_and_rng_required():
    cam = CameraModel(320, 240, 300.0, 300.0, 159.5, 119.5, 1 / 24000, 1 / 8000, 20.0)
    scene = Scene([LED(0, -1, "illumination", (0, 0, 2.0), 0.17, Constant(), 3e7)], 1.3e6)
    a, _ = render_frame(scene, cam, Pose((0, 0, 0)), 0.0, None, noise=False)
    b, _ = render_frame(scene, cam, Pose((0, 0, 0)), 0.0, None, noise=False)
    c, _ = render_frame(scene, cam, Pose((0, 0, 0)), 0.0, np.random.default_rng(0))
    np.testing.assert_array_equal(a, b)
    assert np.abs(a.astype(int) - c.astype(int)).max() > 0
    assert np.abs(a.astype(float) - c.astype(float)).mean() < 2.0
    with pytest.raises(ValueError, match="rng"):
        render_frame(scene, cam, Pose((0, 0, 0)), 0.0, None)


def test_gamma_tone_curve():
    lin = SensorModel(black_level_dn=0.0, dark_current_e_per_s=0.0, gain_dn_per_e=1.0, full_well_e=1e9)
    g22 = SensorModel(black_level_dn=0.0, dark_current_e_per_s=0.0, gain_dn_per_e=1.0, full_well_e=1e9, gamma=2.2)
    e = np.array([[0.0, 10.0, 64.0, 128.0, 255.0]])
    np.testing.assert_array_equal(lin.digitise(e, 1e-4, None, noise=False), [[0, 10, 64, 128, 255]])
    want = np.rint(255 * (e / 255) ** (1 / 2.2))
    np.testing.assert_array_equal(g22.digitise(e, 1e-4, None, noise=False), want)
    for bg in (64.0, None):  # table sampler and direct sampling agree
        noisy = g22.digitise(np.full((200, 200), 64.0), 1e-4, np.random.default_rng(0), background_e=bg)
        assert abs(noisy.mean() - want[0, 2]) < 1.0
        sd_ref = (64 / 255) ** (1 / 2.2 - 1) / 2.2 * np.sqrt(64 + 3.0**2)  # d tone / dx * sqrt(shot + read)
        assert abs(noisy.std() / sd_ref - 1) < 0.08

"""The centre the decoder measures through a lens: an ellipse fitted to the disc outline's crossings
of the read-out lines (:func:`occjax.geometry.rolling_shutter.sampled_outline_centre`), against
``cv2.fitEllipseDirect`` on the crossings of the exact outline (the disc's rim projected through
the lens, a 40000-point polyline) with every line, as the decoder samples it."""

import cv2
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from occjax.geometry.camera import RadialTangential, pinhole, project_camera_points
from occjax.geometry.rolling_shutter import line_axis, outline_centre_px

PHONE_PHOTO_LENS = (0.08, -0.2, 0.0008, -0.0005, 0.1)  # the phone-photo scenarios' lens (meta.json)
T = np.linspace(0.0, 2 * np.pi, 40000, endpoint=False)


def _crossings(uv, li):
    """The polyline's crossings (M, 2) px of the lines (integer values of coordinate ``li``)."""
    l, o = uv[:, li], uv[:, 1 - li]
    l2, o2 = np.roll(l, -1), np.roll(o, -1)
    pts = []
    for q in range(int(np.ceil(l.min())), int(np.floor(l.max())) + 1):
        s = (l - q) * (l2 - q) < 0
        x = o[s] + (q - l[s]) / (l2[s] - l[s]) * (o2[s] - o[s])
        for xx in x:
            p = [0.0, 0.0]
            p[li], p[1 - li] = q, xx
            pts.append(p)
    return np.array(pts)


def _fit_centre(pts):
    mu = pts.mean(0)
    return np.array(cv2.fitEllipseDirect((pts - mu).astype(np.float32))[0]) + mu


def _discs(rng, n):
    """n tilted discs (centre (3,) m camera frame, unit normal (3,)) spread to the image corners."""
    out = []
    for _ in range(n):
        X = np.array([rng.choice([-1, 1]) * rng.uniform(0.25, 0.45), rng.choice([-1, 1]) * rng.uniform(0.3, 0.6), 1.0])
        a, b = rng.uniform(0.1, 0.45), rng.uniform(0, 2 * np.pi)
        out.append((X * rng.uniform(1.8, 2.4), np.array([np.sin(a) * np.cos(b), np.sin(a) * np.sin(b), -np.cos(a)])))
    return out


def _rim_px(X, n, r, cam):
    e1 = np.cross(n, [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    P = X + r * (np.cos(T)[:, None] * e1 + np.sin(T)[:, None] * e2)
    return np.asarray(project_camera_points(jnp.asarray(P), cam))


centre = jax.jit(outline_centre_px)


@pytest.mark.parametrize("lens", [PHONE_PHOTO_LENS, (-0.2, 0.05, 0.001, -0.002, 0.0)])
@pytest.mark.parametrize("readout", ["rows", "cols"])
def test_the_model_predicts_the_line_sampled_ellipse_centre(lens, readout):
    """Within 1.5e-3 px of the fit to the line crossings (the lines are discrete: ~40-60 per disc),
    where the uniformly sampled outline's centre (the simulator's rim conic) is up to ~0.01 px off."""
    cam = pinhole(725.0, 379.3, 502.2, distortion=RadialTangential(*lens))
    li = 1 if readout == "rows" else 0
    r = 0.085
    err_line, err_uniform = [], []
    for X, n in _discs(np.random.default_rng(3), 6):
        ref = _fit_centre(_crossings(_rim_px(X, n, r, cam), li))
        args = (jnp.asarray(X), jnp.asarray(n), jnp.asarray(r), cam)
        err_line.append(np.abs(np.asarray(centre(*args, jnp.asarray(line_axis(readout)))) - ref).max())
        err_uniform.append(np.abs(np.asarray(centre(*args)) - ref).max())
    assert max(err_line) < 1.5e-3, err_line
    assert max(err_uniform) > 3 * max(err_line), (err_uniform, err_line)


def test_uniform_sampling_reproduces_the_fit_to_the_whole_outline():
    """axis (0, 0): the centre of an ellipse fitted to the uniformly sampled outline (1e-5 px)."""
    cam = pinhole(725.0, 379.3, 502.2, distortion=RadialTangential(*PHONE_PHOTO_LENS))
    for X, n in _discs(np.random.default_rng(4), 4):
        ref = _fit_centre(_rim_px(X, n, 0.085, cam))
        got = np.asarray(centre(jnp.asarray(X), jnp.asarray(n), jnp.asarray(0.085), cam, jnp.asarray(line_axis(None))))
        np.testing.assert_allclose(got, ref, atol=1e-5)


def test_a_pinhole_outline_centre_does_not_depend_on_the_sampling():
    """Without a lens the outline is an ellipse: the line-sampled fit is the uniform one."""
    cam = pinhole(725.0, 379.3, 502.2)
    for X, n in _discs(np.random.default_rng(5), 3):
        rim = _rim_px(X, n, 0.085, cam)
        got = np.asarray(centre(jnp.asarray(X), jnp.asarray(n), jnp.asarray(0.085), cam, jnp.asarray(line_axis("rows"))))
        np.testing.assert_allclose(got, _fit_centre(_crossings(rim, 1)), atol=1e-3)
        np.testing.assert_allclose(got, _fit_centre(rim), atol=1e-5)

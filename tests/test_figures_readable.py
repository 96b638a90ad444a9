"""The figures issue 16 found unreadable, checked on the drawn matplotlib objects: titles and axis
labels present and inside the canvas, no axis offset text, at most 4 labelled series per panel,
the trajectory with time, height and error ellipses."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import matplotlib
import pytest

matplotlib.use("Agg")

ROOT = Path(__file__).resolve().parents[1]


def _inside(fig, artist):
    """The artist's drawn box lies within the figure (a clipped label does not)."""
    r = fig.canvas.get_renderer()
    bb, fb = artist.get_window_extent(r), fig.bbox
    return bb.x0 >= fb.x0 - 1 and bb.y0 >= fb.y0 - 1 and bb.x1 <= fb.x1 + 1 and bb.y1 <= fb.y1 + 1


@pytest.fixture(scope="module")
def fit_figures():
    """The fit's figures of the shipped recording with rows made from its truth, as Figure objects."""
    from occjax.fit import figures
    from occjax.io import read_recording

    rec = read_recording(ROOT / "datasets" / "default")
    t = rec.truth
    rows = [
        dict(recording=rec.path.name, frame=int(f), status="ok", x_m=x + 0.01, y_m=y, z_m=z, sigma_x_m=0.02,
             sigma_y_m=0.03, sigma_z_m=0.05, error_m=0.01 + 0.001 * k, rms_px=0.2 + 0.01 * k)
        for k, (f, x, y, z) in enumerate(zip(t["frame"], t["x_m"], t["y_m"], t["z_m"], strict=True))
    ]  # fmt: skip
    drawn = []
    real = figures._png
    figures._png = lambda fig: (drawn.append(fig), real(fig))[1]
    try:
        names = list(figures.recording_figures(rec, rows)) + list(figures.run_figures(rows, None))
    finally:
        figures._png = real
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    for fig in drawn:
        FigureCanvasAgg(fig).draw()  # the fit draws on bare Figures (no pyplot)
    return dict(zip(names, drawn, strict=True))


def test_trajectory_shows_time_height_ellipses_and_connected_points(fit_figures):
    from matplotlib.patches import Ellipse

    fig = fit_figures["trajectory.png"]
    top, height = fig.axes[:2]
    assert top.get_xlabel() == "x (m)" and height.get_ylabel() == "height z (m)"
    assert height.get_xlabel().startswith("time (s")  # from the recording's times, not frame numbers
    assert sum(isinstance(p, Ellipse) for p in top.patches) >= 5
    assert any(len(line.get_xdata()) > 10 for line in top.lines if line.get_label() != "truth")  # connected path
    assert any("time" in a.get_ylabel() for a in fig.axes[2:])  # the colour bar is the time
    for text in top.texts:  # the LED labels
        assert _inside(fig, text), text.get_text()


def test_residuals_figure_has_a_title_and_an_unclipped_x_label(fit_figures):
    fig = fit_figures["residuals.png"]
    ax = fig.axes[0]
    assert "median" in ax.get_title()
    assert _inside(fig, ax.xaxis.label) and _inside(fig, ax.yaxis.label)


def test_posterior_shape_panels_have_at_most_four_series_and_readable_legends():
    from occjax.study.run import posterior_shape_figure

    rows = []
    for n in (3, 4):
        for d in (1.0, 2.0, 4.0, 8.0):
            r = dict(n_leds=n, distance_m=d)
            for q in ("depth", "focal"):
                r |= {f"{q}_sd_emcee": 1.1, f"{q}_sd_laplace": 1.0, f"{q}_sd_crlb": 0.9, f"{q}_skew": 0.1}
                r |= {f"{q}_excess_kurtosis": 0.2, f"{q}_ks": 0.05}
            rows.append(r)
    fig = posterior_shape_figure(rows)
    fig.canvas.draw()
    for ax in fig.axes:
        labelled = [ln for ln in ax.lines if not ln.get_label().startswith("_")]
        assert 1 <= len(labelled) <= 4
        assert min(t.get_fontsize() for t in ax.get_legend().get_texts()) >= 8
        assert ax.get_ylabel() and _inside(fig, ax.yaxis.label)


def test_propagation_title_is_words_not_a_keyword_dump():
    from occjax.study.propagation import BASE
    from occjax.study.run import baseline_words

    words = baseline_words(BASE)
    assert "=" not in words and "_" not in words
    assert f"{BASE['n_leds']} LEDs" in words and f"{BASE['sigma_px']:g} px" in words


def test_geometry_degeneracy_axes_have_no_offset_and_the_priors_are_labelled(tmp_path):
    import json

    spec = importlib.util.spec_from_file_location("geometry_degeneracy", ROOT / "scripts" / "geometry_degeneracy.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = json.loads((ROOT / "docs" / "results" / "geometry_degeneracy.json").read_text())
    fig = mod.plot(out, tmp_path / "g.png")
    fig.canvas.draw()
    for ax in fig.axes:
        assert ax.yaxis.get_offset_text().get_text() == "", ax.get_ylabel()
    labels = {t.get_text() for ax in fig.axes for t in ax.texts}
    assert {f"focal prior {100 * float(p):g} %" for p in out["focal_prior"]} <= labels

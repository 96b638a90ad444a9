"""Figures of a fit: error CDF, trajectory over the LED map, reprojection residuals (PNG bytes)."""

from __future__ import annotations

import io

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, metadata={"Software": None})
    _plt().close(fig)
    return buf.getvalue()


def _col(rows, key):
    return np.array([_num(r.get(key)) for r in rows], dtype=float)


def _num(v):
    try:
        return float(v)
    except (TypeError, ValueError):
        return np.nan


def _cdf(ax, values, label):
    v = np.sort(values[np.isfinite(values)])
    if v.size:
        ax.step(
            v * 100,
            np.arange(1, v.size + 1) / v.size,
            where="post",
            label=f"{label} (median {np.median(v) * 100:.1f} cm)",
        )


def recording_figures(rec, rows: list[dict]) -> dict[str, bytes]:
    """trajectory.png (top view: estimate, truth, LEDs) and error_cdf.png when truth exists."""
    if not rows:
        return {}
    plt = _plt()
    out = {}
    x, y = _col(rows, "x_m"), _col(rows, "y_m")
    fig, ax = plt.subplots(figsize=(5, 5))
    leds = np.array([led["position_m"] for led in rec.leds])
    ax.scatter(leds[:, 0], leds[:, 1], marker="s", s=60, c="gold", edgecolors="k", label="LEDs", zorder=3)
    for led in rec.leds:
        ax.annotate(str(led["id"]), led["position_m"][:2], textcoords="offset points", xytext=(4, 4), fontsize=8)
    if rec.truth is not None:
        ax.plot(rec.truth["x_m"], rec.truth["y_m"], "-", c="0.6", lw=1, label="truth")
    ok = np.array([r["status"] == "ok" for r in rows])
    ax.plot(x[ok], y[ok], ".", ms=3, label="estimate")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize=8)
    ax.set_title(f"{rec.path.name}: {ok.sum()}/{len(rows)} frames located")
    out["trajectory.png"] = _png(fig)
    err = _col(rows, "error_m")
    if np.isfinite(err).any():
        fig, ax = plt.subplots(figsize=(5, 3.5))
        _cdf(ax, err, "position error")
        ax.set_xlabel("position error (cm)")
        ax.set_ylabel("CDF")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        out["error_cdf.png"] = _png(fig)
    return out


def run_figures(rows: list[dict], out_dir) -> dict[str, bytes]:
    """error_cdf.png (per recording) and residuals.png (reprojection RMS histogram) for a run."""
    if not rows:
        return {}
    plt = _plt()
    out = {}
    names = sorted({r["recording"] for r in rows})
    err = _col(rows, "error_m")
    if np.isfinite(err).any():
        fig, ax = plt.subplots(figsize=(6, 4))
        for n in names[:12]:
            _cdf(ax, np.array([_num(r["error_m"]) for r in rows if r["recording"] == n]), n)
        if len(names) > 1:
            _cdf(ax, err, "all")
        ax.set_xlabel("position error (cm)")
        ax.set_ylabel("CDF")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        out["error_cdf.png"] = _png(fig)
    rms = _col(rows, "rms_px")
    if np.isfinite(rms).any():
        fig, ax = plt.subplots(figsize=(6, 3.5))
        ax.hist(rms[np.isfinite(rms)], bins=50)
        ax.set_xlabel("reprojection RMS per frame (px)")
        ax.set_ylabel("frames")
        out["residuals.png"] = _png(fig)
    return out

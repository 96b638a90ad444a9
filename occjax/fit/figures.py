"""Figures of a fit: error CDF, trajectory over the LED map, reprojection residuals (PNG bytes).

Drawn with matplotlib's object API (``Figure`` + Agg, no pyplot state) with fixed margins.
"""

from __future__ import annotations

import io

import numpy as np

N_ELLIPSES = 12  # error ellipses drawn along a trajectory (every k-th located frame)


def _figure(w, h, ncols=1, margins=(0.75, 0.6, 0.25, 0.45), **kw):
    """A Figure with fixed margins (left, bottom, right, top in inches): no layout engine, which
    measured every text box and cost more than drawing (0.2-0.4 s per figure). Titles are set at
    ``y=1.0``: where matplotlib would put them anyway (no ticks on top), without its search for
    overlapping tick labels at every draw (pixel-identical, ~7 % of a figure's CPU)."""
    from matplotlib.figure import Figure

    left, bottom, right, top = margins
    fig = Figure(figsize=(w, h))
    fig.subplots_adjust(left=left / w, bottom=bottom / h, right=1 - right / w, top=1 - top / h, wspace=0.35)
    return fig, fig.subplots(1, ncols, **kw)


def _png(fig) -> bytes:
    """PNG bytes at 110 dpi, zlib level 1: the same pixels as the default level 6, files ~10 %
    larger, a quarter less CPU per figure (the encoder was ~30 % of it)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, metadata={"Software": None}, pil_kwargs={"compress_level": 1})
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


def frame_times(rec, frames: np.ndarray) -> tuple[np.ndarray, str]:
    """Time of each frame (s) from imu.csv or truth.csv ``t_s``, else ``frame / fps``; else the frame index."""
    for table in (rec.imu, rec.truth):
        if table is not None and "t_s" in table.dtype.names and np.isfinite(table["t_s"]).all():
            lookup = dict(zip(table["frame"].astype(int).tolist(), table["t_s"].tolist(), strict=True))
            t = np.array([lookup.get(int(f), np.nan) for f in frames])
            if np.isfinite(t).all():
                return t, "time (s)"
    if rec.fps:
        return frames / rec.fps, "time (s, frame / fps)"
    return frames.astype(float), "frame"


def _ellipses(ax, x, y, sx, sy, color="C0"):
    """Axis-aligned 2-sigma ellipses (x, y sigmas of the Laplace covariance) at up to N_ELLIPSES frames."""
    from matplotlib.patches import Ellipse

    ok = np.flatnonzero(np.isfinite(x) & np.isfinite(sx) & np.isfinite(sy))
    if not ok.size:
        return
    for k in ok[:: max(1, ok.size // N_ELLIPSES)]:
        ax.add_patch(Ellipse((x[k], y[k]), 4 * sx[k], 4 * sy[k], fill=False, ec=color, lw=0.8, alpha=0.8))
    ax.plot([], [], "o", mfc="none", mec=color, label="2σ (x, y) error ellipse")


def recording_figures(rec, rows: list[dict]) -> dict[str, bytes]:
    """trajectory.png (top view over the LED map, and height vs time) and error_cdf.png when truth exists."""
    if not rows:
        return {}
    out = {}
    frames = _col(rows, "frame")
    x, y, z = _col(rows, "x_m"), _col(rows, "y_m"), _col(rows, "z_m")
    sx, sy, sz = _col(rows, "sigma_x_m"), _col(rows, "sigma_y_m"), _col(rows, "sigma_z_m")
    ok = np.array([r["status"] == "ok" for r in rows])
    t, t_label = frame_times(rec, frames)
    fig, (ax, axz) = _figure(10.5, 4.8, ncols=2, margins=(0.75, 0.6, 0.25, 0.65), width_ratios=(1.2, 1))
    leds = np.array([led["position_m"] for led in rec.leds])
    ax.scatter(leds[:, 0], leds[:, 1], marker="s", s=60, c="gold", edgecolors="k", label="LEDs", zorder=3)
    for led in rec.leds:
        ax.annotate(
            str(led["id"]),
            led["position_m"][:2],
            textcoords="offset points",
            xytext=(5, 5),
            fontsize=8,
            annotation_clip=False,
        )
    if rec.truth is not None:
        ax.plot(rec.truth["x_m"], rec.truth["y_m"], "-", c="0.6", lw=1.2, label="truth")
        tt, _ = frame_times(rec, rec.truth["frame"])
        axz.plot(tt, rec.truth["z_m"], "-", c="0.6", lw=1.2, label="truth")
    ax.plot(x[ok], y[ok], "-", c="C0", lw=0.6, alpha=0.6)
    sc = ax.scatter(x[ok], y[ok], c=t[ok], s=8, cmap="viridis", zorder=4, label="estimate")
    _ellipses(ax, x[ok], y[ok], sx[ok], sy[ok])
    ax.margins(0.12)  # room for the LED labels
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(fontsize=8, loc="best")
    fig.colorbar(sc, ax=ax, label=t_label, shrink=0.8, pad=0.02)
    ax.set_title("top view", y=1.0)
    axz.plot(t[ok], z[ok], ".-", ms=3, lw=0.6, c="C0", label="estimate")
    band = ok & np.isfinite(sz)
    if band.any():
        axz.fill_between(t[band], (z - 2 * sz)[band], (z + 2 * sz)[band], color="C0", alpha=0.25, label="±2σ")
    axz.set_xlabel(t_label)
    axz.set_ylabel("height z (m)")
    axz.grid(alpha=0.3)
    axz.legend(fontsize=8)
    axz.set_title("height", y=1.0)
    fig.suptitle(f"{rec.path.name}: {ok.sum()}/{len(rows)} frames located")
    out["trajectory.png"] = _png(fig)
    err = _col(rows, "error_m")
    if np.isfinite(err).any():
        fig, ax = _figure(5.5, 3.8)
        _cdf(ax, err, "position error")
        ax.set_xlabel("position error (cm)")
        ax.set_ylabel("fraction of frames")
        ax.set_title(f"{rec.path.name}: position error vs truth", y=1.0)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        out["error_cdf.png"] = _png(fig)
    return out


def run_figures(rows: list[dict], out_dir) -> dict[str, bytes]:
    """error_cdf.png (per recording) and residuals.png (reprojection RMS histogram) for a run."""
    if not rows:
        return {}
    out = {}
    names = sorted({r["recording"] for r in rows})
    err = _col(rows, "error_m")
    if np.isfinite(err).any():
        fig, ax = _figure(6.5, 4.2)
        for n in names[:12]:
            _cdf(ax, np.array([_num(r["error_m"]) for r in rows if r["recording"] == n]), n)
        if len(names) > 1:
            _cdf(ax, err, "all")
        ax.set_xlabel("position error (cm)")
        ax.set_ylabel("fraction of frames")
        ax.set_title(
            f"position error vs truth, {len(names)} recording(s)" + (" (first 12 shown)" if len(names) > 12 else ""),
            y=1.0,
        )
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        out["error_cdf.png"] = _png(fig)
    rms = _col(rows, "rms_px")
    if np.isfinite(rms).any():
        v = rms[np.isfinite(rms)]
        fig, ax = _figure(6.5, 3.8)
        ax.hist(v, bins=50)
        ax.set_xlabel("reprojection RMS per frame (px)")
        ax.set_ylabel("frames")
        ax.set_title(f"reprojection residuals: {v.size} frames, median {np.median(v):.2f} px", y=1.0)
        ax.grid(alpha=0.3)
        out["residuals.png"] = _png(fig)
    return out

"""``occjax study``: run every study, write PNG figures, CSV tables and ``summary.md``.

``quick=True`` runs each study at reduced trial counts (a smoke run, numbers noisy);
the full run is what ``docs/results.md`` quotes.
"""

from __future__ import annotations

import csv
import json
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import jax  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from occjax.study import STUDIES  # noqa: E402

COUNTS = {
    # quick is a smoke run of every code path, not a result: its emcee shape chains stop at 3,000
    # steps (tau is 200-600 steps there, so they are reported not converged; the full run's
    # 20,000 steps is ~70 % of the quick run's time otherwise)
    "quick": dict(
        mc=24, fig29=100, loc=20, loc_emcee=2, shape_d=(2.0, 6.0), shape_n=(3,), cov_lap=100, cov_mc=2, shape_steps=3000
    ),
    "full": dict(
        mc=500,
        fig29=1000,
        loc=300,
        loc_emcee=60,
        shape_d=(1.0, 2.0, 4.0, 8.0),
        shape_n=(3, 4),
        cov_lap=2000,
        cov_mc=100,
        ser_frames=25,
        shape_steps=20000,
    ),
}


def _savefig(fig, path: Path):
    """PNG at 110 dpi; zlib level 1 (same pixels, ~4x faster to encode than PIL's default 6)."""
    fig.savefig(path, dpi=110, pil_kwargs={"compress_level": 1})


def _write_csv(path: Path, rows: list[dict]):
    if not rows:
        return
    keys = list(rows[0].keys())
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})


def _cdf(ax, x, label, **kw):
    x = np.sort(np.asarray(x)[np.isfinite(x)])
    if x.size:
        ax.plot(x * 100, np.arange(1, x.size + 1) / x.size, label=f"{label} (mean {100 * x.mean():.1f} cm)", **kw)


def study_propagation(out: Path, n: dict, key) -> dict:
    from occjax.study.propagation import BASE, SWEEPS, run_sweeps

    res = run_sweeps(key, n["mc"])
    ncol = min(4, len(res))
    nrow = -(-len(res) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4 * ncol, 3.75 * nrow), squeeze=False)
    rows = []
    for ax, (name, r) in zip(axes.ravel(), res.items(), strict=False):
        x = r["values"]
        ax.plot(x, 100 * r["mc_rms"], "o-", label=f"Monte Carlo ({n['mc']} trials, vmap)")
        ax.plot(x, 100 * r["first_order_rms"], "s--", label="first order (jacfwd)")
        ax.plot(x, 100 * r["crlb_rms"], "k:", lw=2, label="CRLB")
        ax.set_xlabel(r["label"])
        ax.set_ylabel("3-D position RMS error (cm)")
        ax.set_title(name.replace("_", " "))
        ax.grid(alpha=0.3)
        for i, v in enumerate(x):
            rows.append(
                dict(
                    sweep=name,
                    value=float(v),
                    mc_rms_m=float(r["mc_rms"][i]),
                    first_order_rms_m=float(r["first_order_rms"][i]),
                    crlb_rms_m=float(r["crlb_rms"][i]),
                    mc_ok_fraction=float(r["ok_fraction"][i]),
                )
            )
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(f"Error propagation through the joint MAP; baseline: {baseline_words(BASE)}", fontsize=9)
    fig.tight_layout()
    _savefig(fig, out / "propagation.png")
    plt.close(fig)
    _write_csv(out / "propagation.csv", rows)
    px = [r for r in rows if r["sweep"] == rows[0]["sweep"]]
    base = min(px, key=lambda r: abs(r["value"] - BASE["sigma_px"]))
    return {"baseline_mc_rms_m": base["mc_rms_m"], "baseline_crlb_rms_m": base["crlb_rms_m"], "sweeps": list(SWEEPS)}


def study_paper(out: Path, n: dict, seed: int) -> dict:
    from occjax.study import paper

    d = paper.distance_errors(n["fig29"], seed)
    fig, ax = plt.subplots(figsize=(6, 4.5))
    _cdf(ax, d["paper_eq6"], "paper ranging eq. (6)")
    _cdf(ax, d["joint_map"], "joint MAP (pose + focal)")
    ax.axvline(10, color="gray", ls=":", label="paper: 10 cm average")
    ax.set_xlabel("distance error (cm)")
    ax.set_ylabel("CDF")
    ax.set_title(f"Fig. 29 re-made: 2 LEDs 0.17 m apart, 2 m, {SIGMA(paper)}")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    _savefig(fig, out / "fig29_distance_cdf.png")
    plt.close(fig)
    _write_csv(
        out / "fig29_distance.csv",
        [dict(paper_eq6_m=float(a), joint_map_m=float(b)) for a, b in zip(*d.values(), strict=True)],
    )

    loc = paper.localization_errors(n["loc"], n["loc_emcee"], seed)
    fig, ax = plt.subplots(figsize=(6, 4.5))
    r3 = loc["3 LEDs"]
    for k, lab in (("paper", "paper pipeline (eq. 18)"), ("joint", "joint solver")):
        e = r3[k]
        ax.hist(100 * e[np.isfinite(e)], bins=30, alpha=0.5, label=f"{lab}: mean {100 * np.nanmean(e):.1f} cm")
    ax.set_xlabel("3-D localisation error (cm)")
    ax.set_ylabel("count")
    ax.set_title(f"Fig. 32 re-made: 3 reference LEDs, {n['loc']} frames")
    ax.legend(fontsize=8)
    fig.tight_layout()
    _savefig(fig, out / "fig32_localization.png")
    plt.close(fig)

    fig, axes = plt.subplots(1, 3, figsize=(16, 4.5), sharey=True)
    rows = []
    labels = {
        "paper": "paper, unweighted (eq. 18)",
        "laplace_weighted": "paper, eq. 19 Laplace weights",
        "emcee_weighted": f"paper, eq. 19 emcee weights ({n['loc_emcee']} frames)",
        "joint": "joint solver",
    }
    for ax, (name, r) in zip(axes, loc.items(), strict=True):
        for k, lab in labels.items():
            _cdf(ax, r[k], lab)
            e = r[k]
            rows.append(
                dict(
                    layout=name,
                    method=k,
                    n=int(np.isfinite(e).sum()),
                    mean_m=float(np.nanmean(e)) if np.isfinite(e).any() else float("nan"),
                    median_m=float(np.nanmedian(e)) if np.isfinite(e).any() else float("nan"),
                    p90_m=float(np.nanpercentile(e, 90)) if np.isfinite(e).any() else float("nan"),
                )
            )
        ax.set_title(f"Fig. 33 re-made: {name}")
        ax.set_xscale("log")
        ax.set_xlabel("3-D localisation error (cm)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        # like-for-like: the unweighted pipeline on the same (first n_emcee) frames as emcee
        e = r["paper"][: n["loc_emcee"]]
        if np.isfinite(e).any():
            rows.append(
                dict(
                    layout=name,
                    method="paper_on_emcee_frames",
                    n=int(np.isfinite(e).sum()),
                    mean_m=float(np.nanmean(e)),
                    median_m=float(np.nanmedian(e)),
                    p90_m=float(np.nanpercentile(e, 90)),
                )
            )
    axes[0].set_ylabel("CDF")
    fig.tight_layout()
    _savefig(fig, out / "fig33_cdf.png")
    plt.close(fig)
    _write_csv(out / "localization.csv", rows)
    return {
        "fig29_mean_m": {k: float(np.nanmean(v)) for k, v in d.items()},
        "localization": rows,
    }


def baseline_words(base: dict) -> str:
    """The propagation baseline (occjax.study.propagation.BASE) in words, for a figure title."""
    b = base
    return (
        f"{b['n_leds']} LEDs {b['spacing_m']:g} m apart on a {b['ceiling_m']:g} m ceiling, camera {b['distance_m']:g} m "
        f"below, {b['offset_xy'][0]:g}/{b['offset_xy'][1]:g} m off centre, roll/pitch/yaw {b['roll_deg']:g}/"
        f"{b['pitch_deg']:g}/{b['yaw_deg']:g} deg, f {b['f_px']:g} px; noise: centres {b['sigma_px']:g} px, gyroscope "
        f"{b['sigma_gyro_deg']:g} deg, focal prior {b['sigma_f_px']:g} px, LED map {100 * b['sigma_led_m']:g} cm"
    )


def SIGMA(paper):  # noqa: N802
    return f"sigma {paper.SIGMA_PX:g} px, gyro {np.rad2deg(paper.SIGMA_GYRO):g} deg"


def study_degeneracy(out: Path) -> dict:
    from occjax.study.degeneracy import correlation_vs_tilt

    res = correlation_vs_tilt()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    rows = []
    for name, r in res.items():
        axes[0].semilogy(r["tilt_deg"], 1 - r["corr_f_depth"], "o-", label=name)
        axes[1].semilogy(r["tilt_deg"], r["sigma_f_px"], "o-", label=name)
        for t, c, s in zip(r["tilt_deg"], r["corr_f_depth"], r["sigma_f_px"], strict=True):
            rows.append(dict(layout=name, tilt_deg=float(t), corr_f_depth=float(c), sigma_f_px=float(s)))
    axes[0].set_ylabel("1 - corr(f, depth)")
    axes[1].set_ylabel("CRLB sigma_f (px), focal prior 10^4 px")
    for ax in axes:
        ax.set_xlabel("camera roll (deg)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("f-depth degeneracy (2 px centres, 2 deg gyroscope, 2 m)")
    fig.tight_layout()
    _savefig(fig, out / "degeneracy.png")
    plt.close(fig)
    _write_csv(out / "degeneracy.csv", rows)
    return {"rows": rows}


def posterior_shape_figure(rows: list[dict]):
    """posterior_shape.png from :func:`occjax.study.posterior_shape.compare`'s rows: a row of panels
    per quantity (depth, focal length), colour per LED count, at most 4 series per panel."""
    fig, axes = plt.subplots(2, 3, figsize=(14, 7), sharex=True, squeeze=False)
    for row, q in enumerate(("depth", "focal")):  # one row per quantity: at most 4 series per panel
        ax_sd, ax_shape, ax_ks = axes[row]
        for c, nl in enumerate(sorted({r["n_leds"] for r in rows})):
            rr = [r for r in rows if r["n_leds"] == nl]
            D, col = [r["distance_m"] for r in rr], f"C{c}"
            ax_sd.plot(D, [r[f"{q}_sd_emcee"] / r[f"{q}_sd_crlb"] for r in rr], "o-", c=col, label=f"emcee, {nl} LEDs")
            ax_sd.plot(
                D, [r[f"{q}_sd_laplace"] / r[f"{q}_sd_crlb"] for r in rr], "x--", c=col, label=f"Laplace, {nl} LEDs"
            )
            ax_shape.plot(D, [r[f"{q}_skew"] for r in rr], "o-", c=col, label=f"skewness, {nl} LEDs")
            ax_shape.plot(D, [r[f"{q}_excess_kurtosis"] for r in rr], "s--", c=col, label=f"excess kurtosis, {nl} LEDs")
            ax_ks.plot(D, [r[f"{q}_ks"] for r in rr], "o-", c=col, label=f"{nl} LEDs")
        ax_sd.axhline(1.0, color="k", lw=0.8, ls=":")
        ax_shape.axhline(0.0, color="k", lw=0.8, ls=":")
        ax_sd.set_ylabel(f"{q}: sigma / CRLB sigma")
        ax_shape.set_ylabel(f"{q}: emcee marginal shape\n(0 for a Gaussian)")
        ax_ks.set_ylabel(f"{q}: KS distance,\nemcee vs Laplace Gaussian")
    for ax in axes.ravel():
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("distance below LED plane (m)")
    fig.suptitle("emcee vs Laplace vs CRLB: depth (top) and focal length (bottom); 3 px centres, focal prior 200 px")
    fig.tight_layout()
    return fig


def study_shape(out: Path, n: dict, seed: int) -> dict:
    from occjax.study.posterior_shape import compare

    rows = compare(
        n["shape_d"], n["shape_n"], sigma_px=3.0, sigma_f_px=200.0, seed=seed, max_steps=n.get("shape_steps", 20000)
    )
    _write_csv(out / "posterior_shape.csv", rows)
    fig = posterior_shape_figure(rows)
    _savefig(fig, out / "posterior_shape.png")
    plt.close(fig)
    return {"rows": rows}


def study_coverage(out: Path, n: dict, seed: int) -> dict:
    from occjax.study.paper import pad
    from occjax.uncertainty.coverage import binomial_ok, emcee_coverage, laplace_coverage, summarise
    from occjax.uncertainty.synthetic import grid_leds, make_truth

    tr = make_truth([0.15, 0.1, 0.5], 0.05, -0.03, 0.4, 600.0)
    leds, mask = pad(grid_leds(4, 0.6, 2.5))  # padded like the paper study: shared compilation
    noise = dict(sigma_px=2.0, sigma_gyro_rad=np.deg2rad(2.0), sigma_f_px=30.0, mask=mask)
    lap = laplace_coverage(jax.random.PRNGKey(seed), tr, leds, n["cov_lap"], **noise)
    mc = emcee_coverage(jax.random.PRNGKey(seed + 1), tr, leds, n["cov_mc"], **noise)
    rows = []
    for method, hits, nn in (("laplace", lap["hits"], n["cov_lap"]), ("emcee", mc["hits"], n["cov_mc"])):
        s = summarise(hits)
        for q, (c68, c95) in s.items():
            rows.append(
                dict(
                    method=method,
                    quantity=q,
                    n_trials=nn,
                    cover68=c68,
                    cover95=c95,
                    ok68=binomial_ok(round(c68 * nn), nn, 0.6827),
                    ok95=binomial_ok(round(c95 * nn), nn, 0.9545),
                )
            )
    _write_csv(out / "coverage.csv", rows)
    return {"rows": rows, "emcee_converged_fraction": float(np.mean(mc["converged"]))}


def _db(x):
    """10 log10, floored at -30 dB (zero contrast when the exposure is a whole number of periods)."""
    return 10 * np.log10(np.maximum(np.asarray(x, dtype=float), 1e-3))


def study_channel(out: Path, n: dict | None = None, seed: int = 0) -> dict:
    from occjax.sim import get_scenario
    from occjax.study.channel import channel_snr, data_rate_bps

    sc = get_scenario("paper-table3")
    cam, sen = sc.camera, sc.sensor
    kw = dict(
        radiance_e_per_s=sc.radiance_e_per_s,
        ambient_e_per_s=sc.ambient_e_per_s,
        focal_px=cam.fx,
        row_time_s=cam.row_time_s,
        read_noise_e=sen.read_noise_e,
        dark_e_per_s=sen.dark_current_e_per_s,
        gain_dn_per_e=sen.gain_dn_per_e,
        full_well_e=sen.full_well_e,
    )
    D = np.linspace(0.5, 6.0, 60)
    shutters = [16000, 8000, 5000, 4000, 3000, 2500]
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.3))
    rows = []
    for sh in shutters:
        r = channel_snr(D, 1.0 / sh, 2000.0, **kw)
        axes[0].plot(D, _db(r["snr"]), label=f"1/{sh} s")
        axes[1].plot(D, _db(r["sinr"]), label=f"1/{sh} s")
        for i in range(0, len(D), 6):
            rows.append(
                dict(
                    shutter_hz=sh,
                    distance_m=float(D[i]),
                    snr_db=float(_db(r["snr"][i])),
                    sinr_db=float(_db(r["sinr"][i])),
                    ber=float(r["ber"][i]),
                )
            )
    for ax, t in zip(axes[:2], ("SNR (dB), eq. 35-36 (Fig. 17)", "SINR (dB) (Fig. 18)"), strict=True):
        ax.set_xlabel("distance (m)")
        ax.set_title(t + ", 2 kHz")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, title="exposure")
    T = np.linspace(1 / 20000, 1 / 1500, 300)
    for fs, ls in ((2000.0, "-"), (4000.0, "--")):
        r = channel_snr(2.0, T, fs, **kw)
        axes[2].plot(1e3 * T, _db(r["snr"]), "C0" + ls, label=f"SNR, {fs / 1e3:g} kHz")
        axes[2].plot(1e3 * T, _db(r["sinr"]), "C3" + ls, label=f"SINR, {fs / 1e3:g} kHz")
    axes[2].set_xlabel("exposure (ms)")
    axes[2].set_ylabel("dB")
    axes[2].set_title("SNR / SINR vs exposure at 2 m")
    axes[2].grid(alpha=0.3)
    axes[2].legend(fontsize=7)
    fig.tight_layout()
    _savefig(fig, out / "fig17_18_channel.png")
    plt.close(fig)
    _write_csv(out / "channel.csv", rows)

    fps = np.arange(5, 61, 5)
    raw, manch, payload = data_rate_bps(fps)
    fig, ax = plt.subplots(figsize=(6, 4.2))
    ax.plot(fps, raw, "o-", label="sampling symbols (1 per frame)")
    ax.plot(fps, manch, "s-", label="Manchester data bits")
    ax.plot(fps, payload, "^-", label="ID payload (5 bits / 12 symbols)")
    ax.axvline(20, color="gray", ls=":", label="paper: >20 fps unreliable on phones")
    ax.set_xlabel("camera frame rate (fps)")
    ax.set_ylabel("rate (bit/s)")
    ax.set_title("Fig. 20 re-made: 2FSOOK data rate vs frame rate")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    _savefig(fig, out / "fig20_datarate.png")
    plt.close(fig)
    # decoder's measured symbol error rate vs the model BER at the same operating points
    from occjax.study.channel_measured import measured_ser

    ser_rows = []
    if n is not None and n.get("ser_frames", 0) > 0:
        ser_rows = measured_ser(
            [1.0, 2.0, 4.0, 6.0, 8.0], [1 / 8000, 1 / 4000, 1 / 3000, 1 / 2500], n["ser_frames"], seed
        )
        for r in ser_rows:
            m = channel_snr(r["distance_m"], r["exposure_s"], 2000.0, **kw)
            m4 = channel_snr(r["distance_m"], r["exposure_s"], 4000.0, **kw)
            r["model_ber_2khz"] = float(m["ber"])
            r["model_ber_sinr_2khz"] = float(m["ber_sinr"])
            r["model_ber_sinr_4khz"] = float(m4["ber_sinr"])
        _write_csv(out / "ser_measured.csv", ser_rows)
    r2 = channel_snr(2.0, 1 / 8000, 2000.0, **kw)
    return {
        "ser": ser_rows,
        "snr_db_2m_8khz": float(10 * np.log10(r2["snr"])),
        "sinr_db_2m_8khz": float(10 * np.log10(r2["sinr"])),
        "ber_2m_8khz": float(r2["ber"]),
        "data_rate_20fps": [float(x) for x in data_rate_bps(20)],
    }


def run_study(out_dir, quick: bool = False, seed: int = 0, only=None, counts=None, stage=None) -> dict:
    """Run the studies (all of :data:`occjax.study.STUDIES`, or the names in ``only``) into
    ``out_dir``; returns the summary dict (also written as ``summary.json`` and ``summary.md``).
    ``counts`` overrides entries of :data:`COUNTS`. stage(name, i, n), if given, is called as
    study i of n (from 1) starts."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    n = {**COUNTS["quick" if quick else "full"], **(counts or {})}
    key = jax.random.PRNGKey(seed)
    summary = {"mode": "quick" if quick else "full", "seed": seed, "counts": n, "timings_s": {}}
    todo = tuple(STUDIES) if only is None else tuple(only)
    for name in todo:
        if name not in STUDIES:
            raise ValueError(f"unknown study {name!r}; choose from {', '.join(STUDIES)}")
    for i, name in enumerate(todo, start=1):
        if stage:
            stage(name, i, len(todo))
        t0 = time.perf_counter()
        if name == "propagation":
            summary[name] = study_propagation(out, n, key)
        elif name == "paper":
            summary[name] = study_paper(out, n, seed)
        elif name == "degeneracy":
            summary[name] = study_degeneracy(out)
        elif name == "shape":
            summary[name] = study_shape(out, n, seed)
        elif name == "coverage":
            summary[name] = study_coverage(out, n, seed)
        elif name == "channel":
            summary[name] = study_channel(out, n, seed)
        summary["timings_s"][name] = time.perf_counter() - t0
    (out / "summary.json").write_text(json.dumps(summary, indent=1, default=_json_default))
    (out / "summary.md").write_text(summary_markdown(summary))
    return summary


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def summary_markdown(s: dict) -> str:
    L = [f"# occjax study ({s['mode']}, seed {s['seed']})", ""]
    if "propagation" in s:
        p = s["propagation"]
        L += [
            "## Error propagation (propagation.png, propagation.csv)",
            f"Baseline ({p['sweeps'][0]} sweep point nearest the baseline) 3-D RMS: Monte Carlo "
            f"{100 * p['baseline_mc_rms_m']:.1f} cm, "
            f"CRLB {100 * p['baseline_crlb_rms_m']:.1f} cm.",
            "",
        ]
    if "paper" in s:
        p = s["paper"]
        L += ["## Paper figures (fig29_distance_cdf.png, fig32_localization.png, fig33_cdf.png)", ""]
        L += [
            f"- Fig. 29 mean distance error: paper eq. (6) {100 * p['fig29_mean_m']['paper_eq6']:.1f} cm, "
            f"joint MAP {100 * p['fig29_mean_m']['joint_map']:.1f} cm (paper: 10 cm).",
            "",
            "| layout | method | n | mean (cm) | median (cm) | 90 % (cm) |",
            "|---|---|---|---|---|---|",
        ]
        for r in p["localization"]:
            L.append(
                f"| {r['layout']} | {r['method']} | {r['n']} | {100 * r['mean_m']:.1f} | "
                f"{100 * r['median_m']:.1f} | {100 * r['p90_m']:.1f} |"
            )
        L.append("")
    if "degeneracy" in s:
        L += [
            "## f-depth degeneracy (degeneracy.png, degeneracy.csv)",
            "",
            "| layout | tilt (deg) | corr(f, depth) |",
            "|---|---|---|",
        ]
        for r in s["degeneracy"]["rows"]:
            if r["tilt_deg"] in (0.0, 10.0, 40.0):
                L.append(f"| {r['layout']} | {r['tilt_deg']:g} | {r['corr_f_depth']:.4f} |")
        L.append("")
    if "shape" in s:
        L += [
            "## emcee vs Laplace vs CRLB (posterior_shape.png, posterior_shape.csv)",
            "",
            "| LEDs | distance (m) | chain converged (tau max) | depth sd emcee/Laplace/CRLB (m) | depth skew | "
            "depth KS | focal skew | focal KS |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for r in s["shape"]["rows"]:
            L.append(
                f"| {r['n_leds']} | {r['distance_m']:g} | {r['converged']} ({r['tau_max']:.0f}) | "
                f"{r['depth_sd_emcee']:.3f} / {r['depth_sd_laplace']:.3f} / "
                f"{r['depth_sd_crlb']:.3f} | {r['depth_skew']:.2f} | {r['depth_ks']:.3f} | {r['focal_skew']:.2f} | "
                f"{r['focal_ks']:.3f} |"
            )
        L.append("")
    if "coverage" in s:
        L += [
            "## Coverage of nominal intervals (coverage.csv)",
            "",
            "| method | quantity | trials | 68 % | 95 % | binomial ok (p > 1e-3) |",
            "|---|---|---|---|---|---|",
        ]
        for r in s["coverage"]["rows"]:
            L.append(
                f"| {r['method']} | {r['quantity']} | {r['n_trials']} | {r['cover68']:.3f} | {r['cover95']:.3f} | "
                f"{r['ok68'] and r['ok95']} |"
            )
        L.append("")
    if "channel" in s:
        c = s["channel"]
        L += [
            "## Channel (fig17_18_channel.png, fig20_datarate.png, channel.csv)",
            f"At 2 m, 1/8000 s, 2 kHz: SNR {c['snr_db_2m_8khz']:.1f} dB, SINR {c['sinr_db_2m_8khz']:.1f} dB, "
            f"BER = Q(sqrt(SNR)) = {c['ber_2m_8khz']:.2e}. Data rate at 20 fps: "
            f"{c['data_rate_20fps'][0]:g} symbols/s, {c['data_rate_20fps'][1]:g} Manchester bit/s, "
            f"{c['data_rate_20fps'][2]:.2f} ID bit/s.",
            "",
        ]
        if c.get("ser"):
            L += [
                "Decoder symbol error rate on simulated frames (ser_measured.csv) vs the model's "
                "Q(sqrt(SNR)) and Q(sqrt(SINR)):",
                "",
                "| exposure (s) | distance (m) | trials | errors (erasures) | SER | model Q(sqrt(SNR)) 2 kHz | "
                "Q(sqrt(SINR)) 2 / 4 kHz |",
                "|---|---|---|---|---|---|---|",
            ]
            for r in c["ser"]:
                L.append(
                    f"| 1/{1 / r['exposure_s']:.0f} | {r['distance_m']:g} | {r['trials']} | {r['errors']} "
                    f"({r['erasures']}) | {r['ser']:.3f} | {r['model_ber_2khz']:.1e} | "
                    f"{r['model_ber_sinr_2khz']:.1e} / {r['model_ber_sinr_4khz']:.1e} |"
                )
            L.append("")
    L += ["## Timings (s)", ""] + [f"- {k}: {v:.1f}" for k, v in s["timings_s"].items()]
    return "\n".join(L) + "\n"

"""The phone simulator against real phone photographs of tone beacons.

Measures, with the same code on both, what a decoder sees around a beacon:

- the halo: mean level in shells of r / R (R the disc radius) relative to the disc, linear light
  (the JPEG's sRGB values decoded, the 1 DN pedestal removed);
- how deeply the halo is banded: the halo rows above and below the disc, column by column,
  regressed on the disc's own column profile (1 = modulated as deeply as the disc);
- the extent of the banded halo along the read-out axis (lines whose halo stays above 0.5 DN of
  the JPEG, within one disc radius of the centre line);
- the disc's radiance profile along the bands (the brightest pixels of each row, against the row's
  distance from the centre).

Real: ``../shared/real/luxapose-chandelier0`` (Nokia Lumia 1020, 4352 x 7712 portrait, read-out
along columns, 21.035 us/line, 60 us, ISO 400). Simulated: the same camera geometry (5620 px,
21.035 us/line, 60 us) with the phone scenarios' sensor (Bayer mosaic, sRGB), glare and dome discs
(``occjax.sim.scenarios``), four 15 cm beacons 2-5 kHz facing the camera 11 m away, colour JPEG
q = 90 (4:2:0); both measured on their gray conversion.

    python scripts/sim_vs_real_photo.py [--real DIR] [--out docs/figures/sim_vs_real_photo.png]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import cv2
import numpy as np

SHELLS = ((1.2, 1.5), (1.5, 2.0), (2.0, 2.5), (2.5, 3.0), (3.0, 4.0))
LUMIA_GLARE = dict(fraction=0.025, r0_px=55.0, power=5.0, radius_px=250)  # matched to the real photos


def srgb_to_linear(v):
    v = np.asarray(v, dtype=np.float64)
    return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)


def linear_dn(gray):
    """JPEG gray (0..255, sRGB, 1 DN pedestal) -> linear DN."""
    return 255.0 * srgb_to_linear(np.maximum(gray.astype(np.float64) - 1.0, 0.0) / 255.0)


def find_beacons(gray, r_range=(30.0, 50.0), isolation=5.0):
    """Beacon discs (u, v, R) in a portrait image banded along its columns: blobs of a blurred
    threshold, R from the bright rows' extent (the bands run along v), isolated from each other."""
    m = (cv2.GaussianBlur(gray.astype(np.float32), (0, 0), 5) > 40).astype(np.uint8)
    m = cv2.dilate(m, np.ones((15, 15), np.uint8))
    n, _, st, _ = cv2.connectedComponentsWithStats(m)
    found = []
    for i in range(1, n):
        x, y, w, h, _ = st[i]
        sub = gray[y : y + h, x : x + w] > 30
        rows, cols = np.nonzero(sub.any(1))[0], np.nonzero(sub.any(0))[0]
        if not rows.size:
            continue
        R = 0.5 * (rows[-1] - rows[0] + 1)
        found.append((x + 0.5 * (cols[0] + cols[-1]), y + 0.5 * (rows[0] + rows[-1]), R))
    out = []
    for k, (u, v, R) in enumerate(found):
        near = [np.hypot(u - a, v - b) for j, (a, b, _) in enumerate(found) if j != k]
        if r_range[0] <= R <= r_range[1] and min(near, default=np.inf) > isolation * R:
            out.append((float(u), float(v), float(R)))
    return out


def measure(gray, u, v, R):
    lin = linear_dn(gray)
    H = int(6 * R)
    u0, v0 = int(u) - H, int(v) - H
    c = lin[max(v0, 0) : v0 + 2 * H, max(u0, 0) : u0 + 2 * H]
    g = gray[max(v0, 0) : v0 + 2 * H, max(u0, 0) : u0 + 2 * H].astype(np.float64)
    vv, uu = np.mgrid[: c.shape[0], : c.shape[1]]
    uu, vv = uu + max(u0, 0) - u, vv + max(v0, 0) - v
    r = np.hypot(uu, vv) / R
    disc = c[r < 0.8].mean()
    halo = [float(c[(r >= a) & (r < b)].mean() / disc) for a, b in SHELLS]
    # banding of the halo: halo rows (1.2-2.5 R above and below) against the disc's rows, per column
    cols = np.nonzero(np.abs(uu[0]) < 0.8 * R)[0]
    in_disc = np.abs(vv[:, 0]) < 0.5 * R
    in_halo = (np.abs(vv[:, 0]) > 1.2 * R) & (np.abs(vv[:, 0]) < 2.5 * R)
    p_disc = c[np.ix_(in_disc, cols)].mean(0)
    p_halo = c[np.ix_(in_halo, cols)].mean(0)
    slope = np.polyfit(p_disc, p_halo, 1)[0]
    depth = float(slope * p_disc.mean() / p_halo.mean())
    corr = float(np.corrcoef(p_disc, p_halo)[0, 1])
    # banded extent along the read-out axis (u): lines whose halo band (|v| < R) is 0.5 DN above the room
    band = g[np.abs(vv[:, 0]) < R].mean(0) - np.median(g)
    lit = np.nonzero(band > 0.5)[0]
    extent = int(lit[-1] - lit[0] + 1) if lit.size else 0
    # disc profile along the bands (v): brightest pixels of each row vs the row's offset
    prof = []
    for t in np.linspace(-0.9, 0.9, 9):
        row = int(round(v + t * R))
        half = np.sqrt(1 - t * t) * R * 0.85
        prof.append(float(np.percentile(lin[row, int(u - half) : int(u + half) + 1], 95)))
    prof = np.array(prof) / prof[4]
    return {"u": u, "v": v, "R": R, "halo": halo, "halo_band_depth": depth, "halo_band_corr": corr,
            "banded_lines": extent, "disc_profile": prof.tolist()}  # fmt: skip


def render_replica(seed=0):
    """One photo of four 15 cm beacons 11 m away on the real photos' camera geometry."""
    from occjax.sim import Simulation
    from occjax.sim import trajectory as T
    from occjax.sim.optics import CameraModel
    from occjax.sim.psf import GlarePSF
    from occjax.sim.scenarios import DOME, LedSpec, phone_photo_tone

    cam = CameraModel(4352, 7712, 5620.0, 5620.0, 2175.5, 3855.5, 21.035e-6, 60e-6, 2.0, readout_axis="cols",
                      psf_sigma_px=1.0, glare=GlarePSF(**LUMIA_GLARE))  # fmt: skip
    inch = 0.0254
    xy = ((31.75, -19.25), (6.25, 28.5), (-7.0, -9.0), (-42.0, -13.0))
    leds = tuple(
        LedSpec("tone", (x * inch, y * inch, 11.0), i + 1, 0.15, tone_hz=f, profile=DOME)
        for i, ((x, y), f) in enumerate(zip(xy, (2000.0, 3000.0, 4000.0, 5000.0), strict=True))
    )
    sc = dataclasses.replace(
        phone_photo_tone(), name="lumia-replica", camera=cam, leds=leds, mirrors=(), default_frames=1,
        trajectory=lambda n, fps, rng: T.static(n, (0.0, 0.0, 0.0), 0.0, 0.0, 0.0),
    )  # fmt: skip
    sim = Simulation(sc, 1, seed=seed)
    return sim.frame(0, with_truth=False)[0]


def summarise(rows):
    a = lambda k: np.array([r[k] for r in rows], dtype=np.float64)
    return {
        "n": len(rows),
        "R_px": a("R").tolist(),
        "halo_over_disc_median": np.median(a("halo"), 0).tolist(),
        "halo_over_disc_min": a("halo").min(0).tolist(),
        "halo_over_disc_max": a("halo").max(0).tolist(),
        "halo_band_depth": a("halo_band_depth").tolist(),
        "halo_band_corr": a("halo_band_corr").tolist(),
        "banded_lines": a("banded_lines").tolist(),
        "disc_profile_median": np.median(a("disc_profile"), 0).tolist(),
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--real", default="../shared/real/luxapose-chandelier0")
    ap.add_argument("--out", default="docs/figures/sim_vs_real_photo.png")
    ap.add_argument("--json", default="benchmarks/results/sim_vs_real_photo.json")
    args = ap.parse_args()
    real = []
    for f in sorted(Path(args.real).glob("*.jpg")):
        gray = cv2.cvtColor(cv2.imread(str(f)), cv2.COLOR_BGR2GRAY)
        real += [dict(measure(gray, *b), photo=f.name) for b in find_beacons(gray)]
    img = render_replica()
    img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if img.ndim == 3 else img  # as the real photos are measured
    sim = [measure(img, *b) for b in find_beacons(img)]
    res = {"real": summarise(real), "sim": summarise(sim), "shells_r_over_R": SHELLS, "glare": LUMIA_GLARE}
    for name in ("real", "sim"):
        s = res[name]
        print(f"{name}: {s['n']} beacons, R = {np.round(s['R_px'], 1).tolist()} px")
        print(
            "  halo / disc (linear) by shell",
            SHELLS,
            ":",
            np.array2string(np.array(s["halo_over_disc_median"]), precision=5),
        )
        print(
            "  halo band depth",
            np.round(s["halo_band_depth"], 2).tolist(),
            "corr",
            np.round(s["halo_band_corr"], 2).tolist(),
        )
        print("  banded lines", s["banded_lines"], " disc profile", np.round(s["disc_profile_median"], 2).tolist())
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(res, indent=1) + "\n")
    figure(real, sim, args.out)
    print(f"wrote {args.json} and {args.out}")


def figure(real, sim, out):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    mid = [0.5 * (a + b) for a, b in SHELLS]
    fig, ax = plt.subplots(1, 3, figsize=(14, 4.2))
    for rows, style, label in ((real, dict(color="0.4", lw=1, marker="o", ms=3), "real (Lumia 1020)"),
                               (sim, dict(color="C3", lw=1.8, marker="s", ms=4), "simulated")):  # fmt: skip
        for k, r in enumerate(rows):
            ax[0].semilogy(mid, np.maximum(r["halo"], 1e-6), **style, label=label if k == 0 else None)
            ax[2].plot(np.linspace(-0.9, 0.9, 9), r["disc_profile"], **style, label=label if k == 0 else None)
        ax[1].scatter([r["banded_lines"] for r in rows], [r["halo_band_depth"] for r in rows], color=style["color"],
                      marker=style["marker"], label=label)  # fmt: skip
    ax[0].set(xlabel="distance from the disc centre r / R", ylabel="halo / disc level (linear light)",
              title="Halo around a beacon")  # fmt: skip
    ax[1].set(xlabel="banded halo extent along the read-out (lines)", ylabel="halo band depth (1 = as deep as the disc)",
              title="Bands in the halo")  # fmt: skip
    ax[2].set(
        xlabel="position along the bands v / R", ylabel="on-level / centre (linear)", title="Disc radiance profile"
    )
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    fig.tight_layout()
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)


if __name__ == "__main__":
    main()

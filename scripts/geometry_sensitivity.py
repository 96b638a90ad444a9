"""Paper eq. (22)-(25): distance error for a 1 px error of the LED-pair image length, over distance.

Analytic curve (eq. 25: d' = AB f / (a - 1)) and a projection check (project the pair with
occjax.geometry.project, shorten the image by 1 px, range with eq. 4), f = 600 px, AB = 0.17 m (the
paper's LED spacing). Also the 1-sigma distance error for 1 px isotropic noise on both centres.
Writes docs/figures/geometry_sensitivity.png and docs/results/geometry_sensitivity.json.
"""

import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from occjax import geometry as cam  # noqa: E402
from occjax.geometry import ranging as rg  # noqa: E402

F, AB = 600.0, 0.17


def main():
    d = np.linspace(0.5, 3.0, 26)
    analytic = np.asarray(rg.sensitivity_parallel(AB, d, F))
    check = []
    for dist in d:
        P = np.array([[-AB / 2, 0, 3.0], [AB / 2, 0, 3.0]])
        rv, tv = cam.pose_from_attitude(np.array([0.0, 0.0, 3.0 - dist]), 0.0, 0.0)
        uv = np.asarray(cam.project(P, rv, tv, cam.pinhole(F)))
        a = np.linalg.norm(uv[1] - uv[0])
        check.append(float(rg.distance_parallel(AB, a - 1.0, F)) - dist)
    check = np.array(check)
    # isotropic 1 px noise on both centres: sigma_a = sqrt(2) px along the line -> sigma_d = d^2 sqrt(2) / (AB f)
    sigma_noise = d**2 * np.sqrt(2) / (AB * F)
    d_3cm = float(np.sqrt(0.03 * AB * F))
    out = dict(
        focal_px=F,
        led_spacing_m=AB,
        distance_m=d.tolist(),
        delta_d_1px_m=analytic.tolist(),
        delta_d_projection_check_m=check.tolist(),
        sigma_d_1px_noise_both_centres_m=sigma_noise.tolist(),
        distance_where_1px_gives_3cm_m=d_3cm,
        at_2m_m=float(rg.sensitivity_parallel(AB, 2.0, F)),
        at_1_75m_m=float(rg.sensitivity_parallel(AB, 1.75, F)),
        max_abs_analytic_minus_projection=float(np.max(np.abs(analytic - check))),
    )
    (ROOT / "docs/results").mkdir(parents=True, exist_ok=True)
    (ROOT / "docs/results/geometry_sensitivity.json").write_text(json.dumps(out, indent=2))
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(d, analytic * 100, label="eq. 25: 1 px shorter image (analytic)")
    ax.plot(d, check * 100, "o", ms=3, label="projection + eq. 4")
    ax.plot(d, sigma_noise * 100, "--", label="1 px noise on both centres (1 sigma)")
    ax.axhline(3.0, color="gray", lw=0.5)
    ax.axvline(d_3cm, color="gray", lw=0.5)
    ax.set_xlabel("distance to LED plane d (m)")
    ax.set_ylabel("distance error (cm)")
    ax.set_title(f"f = {F:.0f} px, LED spacing {AB * 100:.0f} cm")
    ax.legend()
    fig.tight_layout()
    fig.savefig(ROOT / "docs/figures/geometry_sensitivity.png", dpi=120)
    print(json.dumps({k: v for k, v in out.items() if not isinstance(v, list)}, indent=2))


if __name__ == "__main__":
    main()

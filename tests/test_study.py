"""occjax study: tiny smoke run (files exist, numbers sane) and the channel model's closed forms."""

import csv
import json

import numpy as np
import pytest

from occjax.study.channel import channel_snr, data_rate_bps, on_time_range


@pytest.mark.parametrize("T_over_h", [0.3, 1.0, 1.7, 2.0, 3.0, 4.6])
def test_on_time_range_matches_brute_force(T_over_h):
    f = 2000.0
    h = 0.5 / f
    T = T_over_h * h
    t = np.linspace(0, T, 20001)
    dt = t[1] - t[0]
    on = []
    for phase in np.linspace(0, 2 * h, 401, endpoint=False):
        sq = ((t + phase) % (2 * h)) < h
        on.append(np.sum(sq[:-1]) * dt)
    lo, hi = on_time_range(T, f)
    np.testing.assert_allclose([lo, hi], [min(on), max(on)], atol=3 * dt + 2 * h / 400)


def test_channel_monotone_and_rates():
    D = np.array([1.0, 2.0, 4.0])
    r = channel_snr(D, 1 / 8000, 2000.0, radiance_e_per_s=1e6)
    assert np.all(np.diff(r["snr"]) < 0)  # fewer pixels per stripe farther away
    assert np.all(r["sinr"] <= r["snr"])
    # exposure of one full period: no contrast
    assert channel_snr(2.0, 1 / 2000, 2000.0, radiance_e_per_s=1e6)["snr"] == pytest.approx(0.0, abs=1e-9)
    raw, manch, payload = data_rate_bps(20)
    assert (float(raw), float(manch), float(payload)) == pytest.approx((20.0, 10.0, 20 * 5 / 12))


def test_study_smoke(tmp_path):
    from occjax.study import propagation
    from occjax.study.run import run_study

    old = propagation.SWEEPS
    try:
        propagation.SWEEPS = {k: (v[0], v[1][::2], v[2]) for k, v in old.items() if k in ("pixel_noise", "distance")}
        stages = []
        run_study(
            tmp_path,
            quick=True,
            only=("propagation", "channel", "degeneracy"),
            counts={"mc": 16},
            stage=lambda name, i, n: stages.append((i, n, name)),
        )
        assert stages == [(1, 3, "propagation"), (2, 3, "channel"), (3, 3, "degeneracy")]
    finally:
        propagation.SWEEPS = old
    for f in ("propagation.png", "propagation.csv", "fig17_18_channel.png", "fig20_datarate.png", "degeneracy.png"):
        assert (tmp_path / f).stat().st_size > (200 if f.endswith(".csv") else 5000), f
    assert "Error propagation" in (tmp_path / "summary.md").read_text()
    json.loads((tmp_path / "summary.json").read_text())
    rows = list(csv.DictReader(open(tmp_path / "propagation.csv")))
    assert len(rows) == 6
    for r in rows:
        mc, fo, cr = float(r["mc_rms_m"]), float(r["first_order_rms_m"]), float(r["crlb_rms_m"])
        assert 0 < cr <= fo * (1 + 1e-6)  # the bound holds for the first-order estimator
        assert 0.4 < mc / fo < 2.0  # 16 trials: loose, but catches unit/sign errors
    dist = [float(r["crlb_rms_m"]) for r in rows if r["sweep"] == "distance"]
    assert dist == sorted(dist)  # farther is worse
    deg = list(csv.DictReader(open(tmp_path / "degeneracy.csv")))
    c = {(r["layout"], float(r["tilt_deg"])): float(r["corr_f_depth"]) for r in deg}
    assert c[("3x3, 0.6 m", 40.0)] < c[("3x3, 0.6 m", 5.0)] < 1.0


def test_study_cli_lists_and_checks_its_choices(capsys):
    from occjax.cli import build_parser
    from occjax.study import STUDIES

    with pytest.raises(SystemExit):
        build_parser().parse_args(["study", "--out", "x", "--only", "propagatoin"])
    assert "invalid choice" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        build_parser().parse_args(["study", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert all(name in text for name in STUDIES) and "--no-progress" in text


def test_paper_study_compiled_batches_match_per_trial_eager_calls():
    """The jitted batches of occjax.study.paper equal the per-trial eager calls they replace."""
    import jax

    from occjax.geometry.paper_pipeline import paper_pipeline
    from occjax.geometry.ranging import pair_ranging
    from occjax.study import paper
    from occjax.uncertainty.synthetic import make_truth

    n = 2
    trs = paper._truths(np.random.default_rng(3), n)
    rng = np.random.default_rng(3)  # the draw order of _truths
    xy = rng.uniform(-0.3, 0.3, (n, 2))
    rp = np.deg2rad(3.0) * rng.standard_normal((n, 2))
    yaw = rng.uniform(-np.pi, np.pi, n)
    for t in range(n):
        ref = make_truth([xy[t, 0], xy[t, 1], paper.CAM_Z], rp[t, 0], rp[t, 1], yaw[t], paper.F_PX)
        for a, b in zip(jax.tree_util.tree_leaves(ref), jax.tree_util.tree_leaves(trs), strict=True):
            np.testing.assert_allclose(np.asarray(b)[t], np.asarray(a), rtol=1e-12, atol=1e-15)
    leds, mask = paper.pad(paper.layouts()["4 LEDs"])
    keys = jax.random.split(jax.random.PRNGKey(0), n)
    fr = paper._frames(keys, trs, leds, mask)
    pos, st = paper._paper_batch(fr, leds, mask)
    w = np.linspace(0.5, 1.5, 36)[None].repeat(n, 0)
    pos_w, st_w = paper._paper_batch(fr, leds, mask, w)
    h = paper._pair_ranging_vmap(leds[0], leds[1], fr.obs.uv_px, fr.obs.imu_rp_rad)
    for t in range(n):
        uv, g = np.asarray(fr.obs.uv_px[t]), np.asarray(fr.obs.imu_rp_rad[t])
        for weights, p, s in ((None, pos, st), (w[t], pos_w, st_w)):
            r = paper_pipeline(uv, leds, mask > 0, paper.F_PX, g[0], g[1], *paper.PP, weights=weights)
            assert int(r.status) == int(s[t])
            np.testing.assert_allclose(p[t], np.asarray(r.position_m), rtol=1e-12)
        r = pair_ranging(leds[0], leds[1], uv[0], uv[1], paper.F_PX, *paper.PP, g[0], g[1])
        np.testing.assert_allclose(float(h[t]), float(r.h), rtol=1e-12)

"""A fixed focal length nothing has tested is not an `ok` fix (issue 12 item 4, occjax.focal_check):
`--focal-px` without camera.fx on near-level frames comes back `unverified`, its sigma carrying the
focal's contribution; where the image measures f (tilted frames) the model check decides."""

import copy
import json

import numpy as np
import pytest

from occjax.focal_check import CONFIRM_FRACTION, FOCAL_PRIOR_REL
from occjax.locate import locate_recording

F_TRUE = 650.0  # the renders' focal length (px)


def _without_fx(rec):
    r = copy.deepcopy(rec)
    r.camera = {k: v for k, v in r.camera.items() if k not in ("fx", "fy")}
    return r


def _truth(rec):
    t = rec.truth
    return {int(f): np.array([x, y, z]) for f, x, y, z in zip(t["frame"], t["x_m"], t["y_m"], t["z_m"], strict=True)}


def _led_height(rec):
    return float(np.mean([led["position_m"][2] for led in rec.leds]))


@pytest.mark.parametrize(
    "factor, options",
    [
        (1.0, {}),  # the recording model (locate's default)
        (3.0, {}),
        (0.9, {"per_frame": True}),  # one prior sigma off
        (3.0, {"per_frame": True}),
        (3.0, {"method": "paper", "paper_variant": "rectified"}),
    ],
)
def test_a_given_focal_on_level_frames_without_camera_fx_is_unverified(rec, decoded, factor, options):
    """datasets/default is a near-level camera 2 m below the LEDs: the image measures f / depth
    only. Every fix still comes back, `unverified`, none `ok` (per frame, at the decoder's 0.03 px,
    a frame whose own tilt measures f may be repaired by the free focal, within its sigma); its depth is the closed form of the
    degeneracy (depth scales with the focal: h F / f_true), and the reported sigma of z contains
    the focal's part: the depth's derivative h / F times the focal's sigma (the 10 % prior combined
with what the frame itself says about f)."""
    r, truth = _without_fx(rec), _truth(rec)
    res = locate_recording(r, decoded=decoded, focal_px=factor * F_TRUE, **options)
    with_fix = [f for f in res.frames if f["position_m"] is not None]
    assert len(with_fix) >= 30
    for f in res.frames:  # per frame, at the decoder's 0.03 px, the last frames' tilt measures f
        if f["status"] == "ok":
            assert options.get("per_frame") and f["rejected_priors"] == ["focal"], f
            err = np.linalg.norm(np.array(f["position_m"]) - truth[f["index"]])
            assert err <= max(5 * np.linalg.norm(f["sigma_m"]), 0.02), f
    unv = [f for f in with_fix if f["status"] == "unverified"]
    assert len(unv) >= 30  # the paper method's approximation fails a few 3x fixes' own check (inconsistent)
    for f in unv:
        assert f["status_reason"].startswith("focal length untested:") and "cm per 1 % of focal" in f["status_reason"]
        assert f["focal_prior_px"] == pytest.approx(FOCAL_PRIOR_REL * factor * F_TRUE)
        s_img = f["focal_image_sigma_px"]
        assert s_img is None or s_img > CONFIRM_FRACTION * f["focal_prior_px"]
        p, t = np.array(f["position_m"]), truth[f["index"]]
        h_true = _led_height(rec) - t[2]
        assert _led_height(rec) - p[2] == pytest.approx(factor * h_true, rel=0.02)  # depth ~ F: closed form
        if f["sigma_m"] is not None:  # the paper method reports none
            h_fit, sp = _led_height(rec) - p[2], f["focal_prior_px"]
            s_f = 1 / np.sqrt(1 / sp**2 + (1 / s_img**2 if s_img else 0.0))  # the prior with the frame's own
            assert f["sigma_m"][2] >= 0.95 * (h_fit / (factor * F_TRUE)) * s_f
            if factor <= 1.0 + FOCAL_PRIOR_REL:  # a focal within its prior: the error within the sigma
                assert np.linalg.norm(p - t) <= 3 * np.linalg.norm(f["sigma_m"])
    assert any("untested by the recording" in w and f"{len(unv)} frame(s) do not" in w for w in res.warnings)


def test_camera_fx_confirms_or_questions_a_given_focal(rec, decoded):
    """--focal-px within 10 % of the recording's camera.fx: confirmed, `ok` as before; 1.5x it:
    neither confirms the other, `unverified` with the disagreement as the prior's sigma."""
    dec = copy.copy(decoded)
    dec.frames = decoded.frames[:6]
    near = locate_recording(rec, decoded=dec, focal_px=1.05 * F_TRUE, per_frame=True)
    assert [f["status"] for f in near.frames] == ["ok"] * 6 and all(f["focal_prior_px"] is None for f in near.frames)
    far = locate_recording(rec, decoded=dec, focal_px=1.5 * F_TRUE, per_frame=True)
    assert [f["status"] for f in far.frames] == ["unverified"] * 6
    assert "1.5x the recording's camera.fx 650 px" in far.frames[0]["status_reason"]
    assert far.frames[0]["focal_prior_px"] == pytest.approx(0.5 * F_TRUE)


@pytest.mark.parametrize("factor", [1.0, 3.0])
def test_where_the_image_measures_the_focal_the_check_decides(tilted, factor):
    """Tilted frames without camera.fx: the true focal is confirmed by each frame's own focal
    sigma (`ok`, not `unverified`); a 3x focal fails the check and the free-focal hypothesis
    repairs it. No `ok` frame is off by more than max(5 sigma, 2 cm)."""
    rec, dec = tilted
    res = locate_recording(_without_fx(rec), decoded=dec, focal_px=factor * F_TRUE, per_frame=True)
    truth = _truth(rec)
    fixes = [f for f in res.frames if f["position_m"] is not None]
    assert len(fixes) >= 8 and all(f["status"] == "ok" for f in fixes)
    for f in fixes:
        err = np.linalg.norm(np.array(f["position_m"]) - truth[f["index"]])
        assert err <= max(5 * np.linalg.norm(f["sigma_m"]), 0.02), f
        if factor == 1.0:
            assert f["focal_image_sigma_px"] <= CONFIRM_FRACTION * f["focal_prior_px"] and not f["rejected_priors"]
        else:
            assert f["rejected_priors"] == ["focal"] and abs(f["focal_px"] - F_TRUE) < 0.1 * F_TRUE


def test_cli_says_unverified_and_still_gives_the_position(default_rec, tmp_path, capsys):
    from conftest import make_variant

    from occjax.cli import main

    meta = json.loads((default_rec / "meta.json").read_text())
    cam = {k: v for k, v in meta["camera"].items() if k not in ("fx", "fy")}
    r = make_variant(default_rec, tmp_path / "nofx", n_frames=12, camera=cam)
    assert main(["locate", str(r), "--focal-px", "650", "--per-frame", "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "unverified" in out and "focal length untested: 650 px (--focal-px)" in out
    assert "12 more frame(s) unverified" in out
    assert main(["locate", str(r), "--focal-px", "650", "--per-frame", "--no-progress", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    fr = doc["frames"][0]
    assert fr["status"] == "unverified" and fr["position_m"] is not None and fr["focal_prior_px"] == 65.0
    assert doc["summary"]["status_counts"] == {"unverified": 12}

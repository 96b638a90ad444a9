"""Read-out (row) time as a calibration result, from any banded capture, with consistency tests.

Per frame, :func:`occjax.decode.rowtime.measure_bands` measures the band frequency ``nu``
(cycles per line) of every banded capture (whole-sensor flicker zones, LED regions) without
knowing the row time. Then:

1. **Tones.** Bands of one LED frequency form a cluster (frequencies within 1 % or 4 combined
   sigma). With several candidate frequencies (the LED map's tones), clusters are matched to
   tones by their ratios, which do not depend on the row time: for each hypothesis "cluster c is
   tone j" (``t = nu_c / f_j``) every cluster takes its nearest tone; the hypothesis explaining
   the most bands within 1 % wins. Two hypotheses explaining as many bands are ambiguous: the
   recording's ``row_time_s`` decides if it has one, else the calibration is refused.
2. **Per tone**, its bands (frames, regions) are combined by :func:`combine_row_times`: the
   inverse-variance mean after rejecting gross outliers (more than ``reject_sigma`` robust
   standard deviations from the median: an occluded LED, a harmonic lock), sigma multiplied by
   the Birge ratio ``max(1, sqrt(chi2 / dof))``; the LED clock's tolerance (``known_hz_rel_sigma``)
   is added in quadrature (``row_time = nu / f``: a 0.1 % frequency error is a 0.1 % row-time error
   that no number of frames averages away).
3. **Across tones**, the same weighted mean with a chi-square test: ``p < P_INCONSISTENT`` warns
   and names the tone that disagrees most (its leave-one-out standardised residual); the sigma is
   Birge-inflated.
4. **Checks that catch a wrong ``known_hz``:** bands at other frequencies than the one given
   (their ratio is printed), a disagreement with the recording's own ``row_time_s`` beyond 3
   combined sigma (with the LED frequency that the recording's row time implies), bands at the
   line Nyquist limit, an exposure that is a multiple of the LED period.

``status`` is ``"ok"`` only when none of these fired; warnings say what and why.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from occjax.calibrate.errors import CalibrationError

P_INCONSISTENT = 1e-3  # chi-square p-value below which tones (or frames) are called inconsistent
SAME_TONE_REL = 0.01  # bands within this relative frequency are one LED frequency (LED clocks: <= ~1 %)
RECORDED_SIGMAS = 3.0  # disagreement with the recording's row_time_s that warns, in combined sigma


@dataclass
class RowTimeResult:
    row_time_s: float
    sigma_row_time_s: float
    frames_used: int
    rejected_frames: list[int]
    skipped_frames: list[int]  # no banded capture found
    chi2_per_dof: float
    birge_ratio: float
    per_frame: list[dict] = field(default_factory=list)  # {frame, row_time_s, sigma_s, used}
    status: str = "ok"  # "ok" | "inconsistent"
    warnings: list[str] = field(default_factory=list)
    per_tone: list[dict] = field(default_factory=list)  # {tone_hz, row_time_s, sigma_s, bands, ...}
    tones_chi2_per_dof: float = math.nan
    tones_p_value: float = math.nan
    recorded_row_time_s: float | None = None
    bands: list[dict] = field(default_factory=list)  # every measured band (Band.to_dict + tone_hz)

    def summary(self) -> dict:
        """The result as JSON-ready values (NaN, e.g. chi2/dof of a single band, becomes None)."""
        return _finite(
            dict(
                row_time_s=self.row_time_s,
                sigma_row_time_s=self.sigma_row_time_s,
                frames_used=self.frames_used,
                rejected_frames=self.rejected_frames,
                skipped_frames=self.skipped_frames,
                chi2_per_dof=self.chi2_per_dof,
                birge_ratio=self.birge_ratio,
                status=self.status,
                warnings=self.warnings,
                per_tone=self.per_tone,
                tones_chi2_per_dof=self.tones_chi2_per_dof,
                tones_p_value=self.tones_p_value,
                recorded_row_time_s=self.recorded_row_time_s,
            )
        )


def _finite(x):
    """NaN / inf -> None inside dicts and lists (JSON has no NaN)."""
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def chi2_sf(x: float, dof: int) -> float:
    """P(chi2_dof > x)."""
    from jax.scipy.special import gammaincc

    return float(gammaincc(0.5 * dof, 0.5 * max(x, 0.0))) if dof > 0 else math.nan


def weighted_mean(values, sigmas):
    """Inverse-variance mean, its bound sigma, chi2 and dof of (values, sigmas)."""
    v, s = np.asarray(values, np.float64), np.asarray(sigmas, np.float64)
    w = 1.0 / s**2
    mean = float(np.sum(w * v) / np.sum(w))
    return mean, float(math.sqrt(1.0 / np.sum(w))), float(np.sum(w * (v - mean) ** 2)), len(v) - 1


def leave_one_out_z(values, sigmas) -> np.ndarray:
    """(v_i - mean of the others) / sqrt(s_i^2 + sigma(mean of the others)^2) for each i."""
    v, s = np.asarray(values, np.float64), np.asarray(sigmas, np.float64)
    w = 1.0 / s**2
    W, S = w.sum(), (w * v).sum()
    m = (S - w * v) / (W - w)
    return (v - m) / np.sqrt(s**2 + 1.0 / (W - w))


def combine_row_times(values, sigmas, frames=None, reject_sigma: float = 5.0) -> RowTimeResult:
    """Combine per-frame row times (s) and their 1-sigma (s); see the module docstring."""
    v = np.asarray(values, np.float64).ravel()
    s = np.asarray(sigmas, np.float64).ravel()
    frames = list(range(len(v))) if frames is None else [int(f) for f in frames]
    if v.shape != s.shape or len(frames) != len(v):
        raise ValueError(f"values, sigmas and frames must have the same length ({v.size}, {s.size}, {len(frames)})")
    ok = np.isfinite(v) & np.isfinite(s) & (s > 0) & (v > 0)
    if not ok.any():
        raise CalibrationError("no frame gave a row-time estimate (is the LED of known frequency in view?)")
    med = np.median(v[ok])
    mad = 1.4826 * np.median(np.abs(v[ok] - med))
    spread = np.maximum(np.maximum(mad, s), 1e-6 * med)
    good = ok & (np.abs(v - med) <= reject_sigma * spread)
    mean, bound, chi2, dof = weighted_mean(v[good], s[good])
    chi2_dof = chi2 / dof if dof > 0 else math.nan
    birge = max(1.0, math.sqrt(chi2_dof)) if dof > 0 else 1.0
    per = [
        dict(frame=f, row_time_s=float(a), sigma_s=float(b), used=bool(g))
        for f, a, b, g in zip(frames, v, s, good, strict=True)
    ]
    return RowTimeResult(
        row_time_s=mean,
        sigma_row_time_s=bound * birge,
        frames_used=len({f for f, g in zip(frames, good, strict=True) if g}),
        rejected_frames=sorted({f for f, o, g in zip(frames, ok, good, strict=True) if o and not g}),
        skipped_frames=sorted({f for f, o in zip(frames, ok, strict=True) if not o}),
        chi2_per_dof=chi2_dof,
        birge_ratio=birge,
        per_frame=per,
    )


# ------------------------------------------------------------------------------ tones <- clusters


def cluster_bands(nu, sigma_nu) -> np.ndarray:
    """Cluster label (B,) per band: sorted by frequency, a new cluster starts where the gap to the
    previous band exceeds both SAME_TONE_REL and 4 combined sigma."""
    nu, sg = np.asarray(nu, np.float64), np.asarray(sigma_nu, np.float64)
    order = np.argsort(nu)
    labels = np.empty(len(nu), int)
    c = 0
    for j, i in enumerate(order):
        if j:
            p = order[j - 1]
            gap = nu[i] - nu[p]
            if gap > max(SAME_TONE_REL * nu[i], 4 * math.hypot(sg[i], sg[p])):
                c += 1
        labels[i] = c
    return labels


@dataclass(frozen=True)
class ToneMatch:
    row_time_s: float  # the hypothesis' row time (from its anchor cluster)
    tone_of_cluster: tuple  # tone index per cluster, or -1 (unexplained)
    explained_bands: int
    misfit: float  # sum over explained clusters of |log(nu / (f t))|


def match_tones(cluster_nu, cluster_count, tones_hz, row_time_range_s, tol: float = SAME_TONE_REL) -> list[ToneMatch]:
    """Hypotheses mapping clusters (median nu (C,), band counts (C,)) onto tones, best first.

    Scale-free: hypothesis (c, j) sets t = nu_c / f_j; each cluster takes the tone nearest in
    log-frequency, explained when within ``tol``. Ranked by explained bands, then misfit;
    hypotheses with the same assignment are merged (their t differ only by measurement)."""
    nu = np.asarray(cluster_nu, np.float64)
    cnt = np.asarray(cluster_count, int)
    fs = np.asarray(tones_hz, np.float64)
    t_lo, t_hi = row_time_range_s
    out = {}
    for c in range(len(nu)):
        for j in range(len(fs)):
            t = nu[c] / fs[j]
            if not t_lo <= t <= t_hi:
                continue
            d = np.abs(np.log(nu[:, None] / (fs[None, :] * t)))  # (C, J)
            best = d.argmin(axis=1)
            hit = d[np.arange(len(nu)), best] <= tol
            assign = tuple(int(b) if h else -1 for b, h in zip(best, hit, strict=True))
            m = ToneMatch(t, assign, int(cnt[hit].sum()), float(d[np.arange(len(nu)), best][hit].sum()))
            if assign not in out or (m.explained_bands, -m.misfit) > (out[assign].explained_bands, -out[assign].misfit):
                out[assign] = m
    return sorted(out.values(), key=lambda m: (-m.explained_bands, m.misfit))


# --------------------------------------------------------------------------------------- driver


def _bands_of_frames(images, nu_range, readout_axis, min_led_px):
    """Bands of every frame; frames with none (or unreadable) are skipped. Also returns the first
    readable image (for the diagnosis of a refusal)."""
    from occjax.decode.rowtime import measure_bands

    bands, used, skipped, first = [], [], [], None
    for k, item in enumerate(images):
        i, img = item if isinstance(item, tuple) else (k, item)
        if isinstance(img, Exception):
            skipped.append(int(i))
            continue
        first = img if first is None else first
        b = measure_bands(img, nu_range, readout_axis=readout_axis, min_led_px=min_led_px, frame=int(i))
        if b:
            bands.extend(b)
            used.append(int(i))
        else:
            skipped.append(int(i))
    return bands, used, skipped, first


def _explain_no_bands(first_image, tones, t_range, readout_axis, exposure_s, n_tried):
    """The refusal message when no frame shows bands at the given frequencies."""
    from occjax.decode.rowtime import measure_bands

    msg = (
        f"no frame shows a banded LED or flicker at {_hz(tones)} with row_time_s in "
        f"[{t_range[0]:g}, {t_range[1]:g}] s ({n_tried} frames tried)"
    )
    hints = []
    if exposure_s:
        dead = [f for f in tones if abs(np.sinc(f * exposure_s)) < 0.05]
        if dead:
            hints.append(
                f"the exposure {exposure_s:g} s is (nearly) a multiple of the LED period at {_hz(dead)}: the "
                "bands cancel; use a shorter exposure that is not a multiple of 1/f"
            )
    if first_image is not None:
        other = measure_bands(first_image, (0.002, 0.5), readout_axis=readout_axis)
        flip = "cols" if readout_axis == "rows" else "rows"
        if not other and measure_bands(first_image, (0.002, 0.5), readout_axis=flip):
            hints.append(f"the bands run along the other image axis: the read-out axis is probably {flip!r}")
        if other:
            b = max(other, key=lambda b: b.amplitude)
            hints.append(
                f"the first frame has bands at {b.nu:.5g} cycles/line, i.e. row_time_s = {b.nu / tones[0]:.4g} s "
                f"at {tones[0]:g} Hz: outside the range searched, so --known-hz is probably wrong"
            )
    if not hints:
        hints.append("point the camera at the LED (or a diffuser it lights), use a short exposure, check --known-hz")
    return msg + ": " + "; ".join(hints)


def _hz(fs) -> str:
    return ", ".join(f"{f:g}" for f in fs) + " Hz"


def _pick_hypothesis(matches, recorded_row_time_s, tones, warns) -> ToneMatch:
    """The best tone hypothesis; rivals explaining as many bands at another row time make it
    ambiguous: the recording's row_time_s decides (warned), else CalibrationError."""
    best = matches[0]
    rivals = [
        m
        for m in matches[1:]
        if m.explained_bands == best.explained_bands and abs(math.log(m.row_time_s / best.row_time_s)) > SAME_TONE_REL
    ]
    if not rivals:
        return best
    alts = [best] + rivals
    listed = ", ".join(f"{m.row_time_s:.4g} s" for m in alts)
    if not recorded_row_time_s:
        raise CalibrationError(
            f"which tone is which is ambiguous from the band ratios: row times {listed} explain the bands at "
            f"{_hz(tones)} equally well; capture more tones at once, or give --known-hz of the LED in view"
        )
    best = min(alts, key=lambda m: abs(math.log(m.row_time_s / recorded_row_time_s)))
    warns.append(
        f"which tone is which is ambiguous from the band ratios alone (row times {listed} explain the bands "
        f"equally): took the one nearest the recording's row_time_s {recorded_row_time_s:.4g} s"
    )
    return best


def _recorded_disagreement(mean, sigma, recorded_row_time_s, tones):
    """Warning text when the result and the recording's row_time_s differ by > RECORDED_SIGMAS, else None."""
    diff = mean - recorded_row_time_s
    if abs(diff) <= RECORDED_SIGMAS * sigma:
        return None
    scale = mean / recorded_row_time_s  # the LED frequencies the recording's row time implies, over the given
    implied = (
        f"the LED blinks at {tones[0] * scale:.5g} Hz, not {tones[0]:g} Hz"
        if len(tones) == 1
        else f"the LEDs blink at {scale:.5g} x their map frequencies"
    )
    return (
        f"row_time_s {mean:.6g} s disagrees with the recording's row_time_s {recorded_row_time_s:.6g} s by "
        f"{100 * diff / recorded_row_time_s:+.3g}% ({diff / sigma:+.1f} sigma): if the LED frequency is right, the "
        f"recording's row_time_s is off; if the recording's is right, {implied}"
    )


def calibrate_row_time(
    images: Iterable,
    known_hz: float | None = None,
    *,
    tones_hz=None,
    readout_axis: str = "rows",
    recorded_row_time_s: float | None = None,
    exposure_s: float | None = None,
    known_hz_rel_sigma: float = 0.0,
    row_time_range_s=(2e-6, 2e-4),
    reject_sigma: float = 5.0,
    min_led_px: float = 20.0,
) -> RowTimeResult:
    """Row time from frames showing LEDs that blink at known frequencies (module docstring).

    images: iterable of arrays, or of ``(index, array)`` pairs (as ``Recording.iter_frames()``
    yields; an Exception in place of an array counts as a skipped frame). ``known_hz``: every
    banded region blinks at this frequency; ``tones_hz``: the frequencies that may be in view (the
    LED map's tones; ``known_hz``, if also given, must be one of them). ``recorded_row_time_s``:
    the recording's own value, compared with the result. ``exposure_s``: for the diagnosis of
    missing bands. ``known_hz_rel_sigma``: relative 1-sigma of the LED frequencies (their clocks).
    """
    warns: list[str] = []
    if known_hz is not None and not (known_hz > 0 and math.isfinite(known_hz)):
        raise ValueError(f"known_hz must be a positive frequency, got {known_hz!r}")
    tones = sorted({float(f) for f in tones_hz}) if tones_hz else []
    if any(not (f > 0 and math.isfinite(f)) for f in tones):
        raise ValueError(f"tones_hz must be positive frequencies, got {tones_hz!r}")
    if known_hz is not None and tones and min(abs(known_hz / f - 1) for f in tones) > 1e-6:
        warns.append(
            f"--known-hz {known_hz:g} is not among the LED map's tones ({_hz(tones)}): using {known_hz:g} Hz only"
        )
        tones = []
    if not tones:
        if known_hz is None:
            raise ValueError("give known_hz (the LED's blink frequency) or tones_hz (the LED map's tones)")
        tones = [float(known_hz)]
    t_lo, t_hi = row_time_range_s
    nu_range = (min(tones) * t_lo, min(0.5, max(tones) * t_hi))

    bands, used_frames, skipped, first = _bands_of_frames(images, nu_range, readout_axis, min_led_px)
    if not bands:
        raise CalibrationError(
            _explain_no_bands(first, tones, row_time_range_s, readout_axis, exposure_s, len(used_frames) + len(skipped))
        )
    nu = np.array([b.nu for b in bands])
    snu = np.maximum(np.array([b.sigma_nu for b in bands]), 1e-15)
    if np.any(nu > 0.45):
        warns.append(
            f"bands at {nu.max():.3f} cycles/line, near the line Nyquist limit 0.5: the LED frequency may alias "
            f"(row time > {0.5 / max(tones):.3g} s at {max(tones):g} Hz)"
        )

    # 1. clusters -> tones
    lab = cluster_bands(nu, snu)
    n_cl = int(lab.max()) + 1
    c_nu = np.array([np.median(nu[lab == c]) for c in range(n_cl)])
    c_cnt = np.array([int((lab == c).sum()) for c in range(n_cl)])
    matches = match_tones(c_nu, c_cnt, tones, row_time_range_s)
    if not matches:
        raise CalibrationError(
            f"the bands ({', '.join(f'{v:.4g}' for v in c_nu)} cycles/line) give no row time in "
            f"[{t_lo:g}, {t_hi:g}] s at {_hz(tones)}"
        )
    best = _pick_hypothesis(matches, recorded_row_time_s, tones, warns)
    inconsistent = False
    unexplained = [c for c in range(n_cl) if best.tone_of_cluster[c] < 0]
    if unexplained:
        inconsistent = True
        desc = "; ".join(
            f"{c_cnt[c]} band(s) at {c_nu[c]:.5g} cycles/line (x{c_nu[c] / (best.row_time_s * tones[0]):.4g} of "
            f"{tones[0]:g} Hz: {c_nu[c] / best.row_time_s:.5g} Hz with this row time)"
            for c in unexplained
        )
        warns.append(
            f"bands at frequencies that no given tone explains were left out: {desc}. Another LED or a wrong "
            "--known-hz? (row time from the other bands)"
        )

    # 2. per tone: combine its bands over frames and regions
    per_tone = []
    band_dicts = []
    for c in range(n_cl):
        for i in np.flatnonzero(lab == c):
            j = best.tone_of_cluster[c]
            band_dicts.append({**bands[i].to_dict(), "tone_hz": tones[j] if j >= 0 else None})
    for j, f in enumerate(tones):
        idx = np.flatnonzero(np.isin(lab, [c for c in range(n_cl) if best.tone_of_cluster[c] == j]))
        if idx.size == 0:
            continue
        r = combine_row_times(nu[idx] / f, snu[idx] / f, [bands[i].frame for i in idx], reject_sigma)
        s_tot = math.hypot(r.sigma_row_time_s, known_hz_rel_sigma * r.row_time_s)
        kinds = sorted({bands[i].kind for i in idx})
        per_tone.append(
            dict(
                tone_hz=f,
                row_time_s=r.row_time_s,
                sigma_s=s_tot,
                sigma_measurement_s=r.sigma_row_time_s,
                bands=int(idx.size),
                kinds=kinds,
                frames_used=r.frames_used,
                rejected_frames=r.rejected_frames,
                chi2_per_dof=r.chi2_per_dof,
                birge_ratio=r.birge_ratio,
                _result=r,
            )
        )
    # 3. across tones
    vals = [p["row_time_s"] for p in per_tone]
    sigs = [p["sigma_s"] for p in per_tone]
    mean, bound, chi2, dof = weighted_mean(vals, sigs)
    p_tones, chi2_dof_tones, birge_t = math.nan, math.nan, 1.0
    if dof > 0:
        chi2_dof_tones = chi2 / dof
        p_tones = chi2_sf(chi2, dof)
        birge_t = max(1.0, math.sqrt(chi2_dof_tones))
        if p_tones < P_INCONSISTENT:
            inconsistent = True
            z = leave_one_out_z(vals, sigs)
            k = int(np.argmax(np.abs(z)))
            others = weighted_mean(np.delete(vals, k), np.delete(sigs, k))[0]
            warns.append(
                f"the tones disagree beyond their sigma (chi2/dof {chi2_dof_tones:.3g}, p = {p_tones:.2g}): "
                f"{per_tone[k]['tone_hz']:g} Hz gives {vals[k]:.6g} s, {z[k]:+.1f} sigma from the others' "
                f"{others:.6g} s. Its LED frequency may be off (pass --known-hz-sigma-rel for the LED clocks' "
                "tolerance) or misassigned; sigma inflated by the Birge ratio"
            )
    sigma = bound * birge_t
    # per-frame view (all tones): for the report and frames_used
    results = [p.pop("_result") for p in per_tone]
    per_frame = [row for r in results for row in r.per_frame]
    frames_used = sorted({row["frame"] for row in per_frame if row["used"]})
    rejected = sorted({f for r in results for f in r.rejected_frames} - set(frames_used))
    # 4. the recording's own row time
    w = _recorded_disagreement(mean, sigma, recorded_row_time_s, tones) if recorded_row_time_s else None
    if w:
        inconsistent = True
        warns.append(w)
    if len(per_tone) == 1:
        chi2_dof_frames, birge_frames = per_tone[0]["chi2_per_dof"], per_tone[0]["birge_ratio"]
    else:
        chi2_dof_frames, birge_frames = chi2_dof_tones, birge_t
    return RowTimeResult(
        row_time_s=mean,
        sigma_row_time_s=sigma,
        frames_used=len(frames_used),
        rejected_frames=rejected,
        skipped_frames=sorted(skipped),
        chi2_per_dof=chi2_dof_frames,
        birge_ratio=birge_frames,
        per_frame=per_frame,
        status="inconsistent" if inconsistent else "ok",
        warnings=warns,
        per_tone=per_tone,
        tones_chi2_per_dof=chi2_dof_tones,
        tones_p_value=p_tones,
        recorded_row_time_s=recorded_row_time_s,
        bands=band_dicts,
    )

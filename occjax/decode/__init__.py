"""OCC receiver: rolling-shutter frames -> LED regions -> symbols -> tracks -> LED IDs.

Pipeline per frame (:func:`decode_frame`): detect band-stacks on a downscaled copy
(:mod:`.regions`), fit the LED outline to the rows' left/right edges for a band-proof sub-pixel
centre (:mod:`.centre`), measure the band frequency by a least-squares spectrum along the readout
axis (:mod:`.frequency`), decide f0/f1/unknown and detect symbol boundaries (:mod:`.symbols`).
Across frames (:func:`decode_recording`): track regions (:mod:`.tracking`), assemble symbol
streams robust to the transmitter's clock offset and decode IDs (:mod:`.stream`, via
:func:`occjax.protocol.decode_stream`), or match tones (:mod:`.tone`). :mod:`.rowtime` estimates
the camera's line time from an LED of known frequency.

The decoder reads only pixels and recording metadata (row_time_s, readout_axis, exposure,
frequencies, LED map ids), never simulator truth.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import warnings

import numpy as np

from occjax.modulation import scheme_of

from .assign import assign
from .frame import FrameParams, decode_frame, decode_frames_p
from .rowtime import RowTimeEstimate, estimate_row_time, row_time_from_lines
from .tracking import Tracker

__all__ = [
    "DecodeResult",
    "DecodeWarning",
    "FrameParams",
    "RowTimeEstimate",
    "decode_frame",
    "decode_recording",
    "estimate_row_time",
]


BATCH_FRAMES = 16  # frames decoded together by decode_recording (docs/performance.md, round 7)
BATCH_PIXELS = 8_000_000  # ... and at most this many pixels (fewer large frames per batch)


class DecodeWarning(UserWarning):
    """Something in the recording does not match what the decoder sees (row time, frequencies...)."""


@dataclasses.dataclass
class DecodeResult:
    """frames: [{index, leds: [{track, id, center_px, radius_px, freq_hz, symbol, confidence, boundary, ...}]}];
    tracks: [{track, id, freq_hz, frames, status, confidence, ...}]; warnings: [str];
    skipped: [{index, name, reason}]; info: what the decoder used (row time and its source...)."""

    frames: list
    tracks: list
    warnings: list
    skipped: list
    info: dict

    def to_dict(self) -> dict:
        return {
            "frames": self.frames,
            "tracks": self.tracks,
            "warnings": self.warnings,
            "skipped": self.skipped,
            "info": self.info,
        }

    def to_json(self, **kw) -> str:
        return json.dumps(_jsonable(self.to_dict()), **kw)


def _jsonable(o):
    if isinstance(o, dict):
        return {str(k): _jsonable(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [_jsonable(v) for v in o]
    if isinstance(o, np.generic):
        o = o.item()
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return o


def _warn(msgs, text):
    msgs.append(text)
    warnings.warn(text, DecodeWarning, stacklevel=3)


def decode_recording(
    rec,
    *,
    row_time_s: float | None = None,
    max_frames: int | None = None,
    min_led_px: float = 20.0,
    tone_tolerance: float = 0.05,
    eps_max: float = 0.015,
    batch_frames: int = BATCH_FRAMES,
    **frame_kw,
) -> DecodeResult:
    """Decode a recording (``occjax.io.Recording``, or anything with the same attributes).

    row_time_s overrides the recording's; if neither is known it is estimated from the bands
    (warned). Corrupt/missing frames are skipped and reported; tracks get IDs from the LED map.
    Frames are read and decoded ``batch_frames`` at a time, fewer where they hold more than
    :data:`BATCH_PIXELS` pixels (:func:`occjax.decode.frame.decode_frames_p`: the same results as
    one at a time; at most that many frames are held in memory).
    """
    if isinstance(batch_frames, bool) or int(batch_frames) != batch_frames or batch_frames < 1:
        raise ValueError(f"batch_frames: must be an integer >= 1, got {batch_frames!r}")
    if max_frames is not None and (isinstance(max_frames, bool) or int(max_frames) != max_frames or max_frames < 1):
        raise ValueError(f"--max-frames: must be an integer >= 1, got {max_frames!r}")
    msgs: list[str] = []
    mod = scheme_of(rec)  # the scheme (occjax.modulation): its frequencies, symbols, track decoder
    scheme = mod.name
    if tone_tolerance is not None and hasattr(mod, "tolerance"):
        mod = copy.copy(mod)
        mod.tolerance = tone_tolerance
    ids = [int(led["id"]) for led in rec.leds]
    freqs = tuple(mod.frequencies_hz)
    rate = mod.symbol_rate_hz
    fps = rec.fps
    info = {"scheme": scheme, "readout_axis": rec.readout_axis}
    tr = row_time_s if row_time_s is not None else rec.row_time_s
    info["row_time_source"] = "argument" if row_time_s is not None else ("recording" if tr is not None else "estimated")
    frames_iter = rec.iter_frames()
    buffered = []
    if tr is None:
        tr, buffered = _estimate_row_time(rec, frames_iter, freqs, min_led_px, msgs)
    info["row_time_s"] = tr
    if fps is None:
        fps = rate if rate else 1.0
        info["fps_source"] = "assumed equal to the symbol rate" if rate else "unknown (1 fps assumed)"
    info["fps"] = fps
    if rec.exposure_s:
        for f in freqs:
            g = abs(np.sinc(f * rec.exposure_s))
            if g < 0.15:
                _warn(
                    msgs,
                    f"exposure_s={rec.exposure_s:g} s integrates over {f * rec.exposure_s:.2f} periods of {f:g} Hz: "
                    f"its bands keep only {g:.0%} contrast and may not be decodable",
                )
        if 1.0 / (2 * max(freqs)) < tr:
            _warn(
                msgs,
                f"{max(freqs):g} Hz is above the line Nyquist limit 1/(2 row_time_s) = "
                f"{1 / (2 * tr):.0f} Hz: bands alias",
            )
    params = FrameParams(
        row_time_s=tr,
        freqs_hz=freqs,
        scheme=scheme,
        readout_axis=rec.readout_axis,
        exposure_s=rec.exposure_s,
        min_led_px=min_led_px,
        **({"drift": mod.drift} if hasattr(mod, "drift") else {}),
        **frame_kw,
    )

    tracker = Tracker()
    frames, skipped = [], []
    n_bright_rejected = 0
    n_done = 0
    batch: list = []  # (index, image) of the frames read and not yet decoded
    n_px = 0  # their pixels

    def frame_source():
        yield from buffered
        yield from frames_iter

    def flush():
        # the batch's frames decoded together (each stage over all their regions), then tracked in order
        nonlocal n_bright_rejected
        if not batch:
            return
        for (i, img), (leds, rej) in zip(batch, decode_frames_p([b[1] for b in batch], params, True), strict=True):
            n_bright_rejected += sum(
                1
                for r in rej
                if r["reason"].startswith("no band")
                or r["reason"] == "too small"
                or r["reason"].startswith("too small")
            )
            shape = np.shape(img)
            tids = tracker.update(
                i, [d["center_px"] for d in leds], [d["radius_px"] for d in leds], image_size=(shape[1], shape[0])
            )
            for d, t in zip(leds, tids, strict=True):
                d["track"] = int(t)
                d["id"] = None
                if not params.binary:
                    d["symbol"] = None
                    d["confidence"] = None
            frames.append({"index": i, "leds": leds})
        batch.clear()

    for i, img in frame_source():
        if max_frames is not None and n_done >= max_frames:
            break
        n_done += 1
        if isinstance(img, Exception):
            name = getattr(img, "name", rec.frame_names()[i] if i < rec.n_frames else str(i))
            skipped.append({"index": i, "name": name, "reason": str(img)})
            _warn(msgs, f"frame {i} ({name}) skipped: {img}")
            continue
        batch.append((i, img))
        n_px += int(np.prod(np.shape(img)[:2]))
        if len(batch) >= batch_frames or n_px >= BATCH_PIXELS:
            flush()
            n_px = 0
    flush()

    tracks = _decode_tracks(frames, mod, ids, tr, fps, eps_max)
    assign_frames(frames, tracks, ids, min_confidence=mod.frame_min_confidence)
    _check_frequencies(frames, freqs, tr, msgs, n_bright_rejected, n_done - len(skipped))
    info["frames_decoded"] = len(frames)
    info["frames_skipped"] = len(skipped)
    return DecodeResult(frames, tracks, msgs, skipped, info)


def assign_frames(frames, tracks, ids, *, min_confidence=None):
    """One LED, one region: in every frame, the regions' tracks are assigned to the map's IDs
    jointly (:func:`occjax.decode.assign.assign` on each track's evidence over the IDs and its
    disc level), so no two regions of a frame claim one LED. Sets per region ``id``,
    ``confidence`` (tones), ``alternatives`` ([[id, log-likelihood relative to the frame's best
    joint assignment], ...] best first, the region's options under the constraint) and
    ``reflection_of`` where a fainter region carries an assigned LED's modulation; per track
    ``id``/``status`` (``reflection`` or ``conflict`` where it lost its ID in a frame).

    min_confidence: the posterior a region's label needs for its ID (tones); None: the track's
    own decision stands (2FSOOK: the stream decoder's), the frame assignment only removes
    double claims."""
    by_track = {t["track"]: t for t in tracks}
    ids = list(ids)
    cache: dict[tuple, object] = {}
    lost: dict[int, list] = {}
    for fr in frames:
        leds = [d for d in fr["leds"] if "_evidence" in by_track[d["track"]]]
        for d in fr["leds"]:
            t = by_track[d["track"]]
            if "_evidence" not in t:
                d["id"] = t["id"]
        if not leds:
            continue
        key = tuple(sorted(d["track"] for d in leds))
        if key not in cache:
            ev = [by_track[k]["_evidence"] for k in key]
            cache[key] = assign(
                np.array([e[0] for e in ev]), np.array([e[1] for e in ev]), [by_track[k]["level"] for k in key]
            )
        a = cache[key]
        for d in leds:
            k = key.index(d["track"])
            t = by_track[d["track"]]
            lab = int(a.label[k])
            conf = float(a.confidence[k])
            own = t["id"] if min_confidence is None else (ids[lab] if lab >= 0 and conf >= min_confidence else None)
            # a record too short for an ID (``_no_id``) takes part as the LED it may be (its rivals'
            # confidence counts it) and can be a reflection, but is given no ID nor a confidence
            d["id"] = own if lab >= 0 and own == ids[lab] and not t.get("_no_id") else None
            if t.get("_no_id"):
                pass
            elif min_confidence is not None:
                d["alternatives"] = [[None if j < 0 else ids[j], s] for j, s in a.options[k]]
                d["confidence"] = conf
            else:
                d["alternatives"] = t["alternatives"]
            if a.reflection_of[k] >= 0:
                d["reflection_of"] = ids[int(a.reflection_of[k])]
            if t["id"] is not None and d["id"] != t["id"]:
                lost.setdefault(t["track"], []).append(d.get("reflection_of"))
    for t in tracks:
        ev = t.pop("_evidence", None)
        t.pop("_no_id", None)
        if ev is None:
            continue
        if min_confidence is not None:  # tones: the track's ID is its frames' common one
            got = {d["id"] for fr in frames for d in fr["leds"] if d["track"] == t["track"]}
            refl = {d.get("reflection_of") for fr in frames for d in fr["leds"] if d["track"] == t["track"]}
            if len(got) == 1 and None not in got:
                t["id"], t["status"] = got.pop(), "ok"
                t["confidence"] = min(d["confidence"] for fr in frames for d in fr["leds"] if d["track"] == t["track"])
            elif got == {None} and len(refl) == 1 and None not in refl:
                t["id"], t["status"], t["reflection_of"] = None, "reflection", refl.pop()
            elif t["status"] == "ok":
                t["id"], t["status"] = None, "ambiguous"
        elif t["track"] in lost:
            r = set(lost[t["track"]])
            t["id"] = None
            if len(r) == 1 and None not in r:
                t["status"], t["reflection_of"] = "reflection", r.pop()
            else:
                t["status"] = "conflict"
    for fr in frames:  # a track's ID applies to its frames only where the frame assignment agrees
        for d in fr["leds"]:
            if d["id"] is not None and by_track[d["track"]]["id"] != d["id"]:
                d["id"] = None


def _decode_tracks(frames, mod, ids, tr, fps, eps_max):
    """Per track: its observations (symbol times and values, frequencies, levels), then the
    scheme's track decoder (:meth:`occjax.modulation.ModulationScheme.track_evidence`)."""
    obs: dict[int, dict] = {}
    binary = mod.symbol_freqs_hz is not None
    for fr in frames:
        i = fr["index"]
        for d in fr["leds"]:
            o = obs.setdefault(
                d["track"],
                {"t": [], "s": [], "f": [], "fs": [], "level": [], "lines": [], "n": 0, "f_sym": {0: [], 1: []},
                 "tone": []},
            )  # fmt: skip
            o["n"] += 1
            if "_tone" in d:  # (tones: the band profile's log-likelihoods, occjax.decode.tone.band_loglik)
                o["tone"].append(d.pop("_tone"))
            o["lines"].append(d["band_lines"][2])
            o["f"].append(d["freq_hz"])
            o["fs"].append(d["freq_sigma_hz"])
            o["level"].append(d["level"])
            if not binary:
                continue
            t_frame = i / fps
            if d.get("boundary"):
                sp = d["split"]
                o["t"] += [
                    t_frame + 0.5 * (sp["first_line"] + sp["line"]) * tr,
                    t_frame + 0.5 * (sp["line"] + sp["last_line"]) * tr,
                ]
                o["s"] += [sp["before"], sp["after"]]
            elif d.get("symbol") is not None:
                o["t"].append(t_frame + d["sample_line"] * tr)
                o["s"].append(d["symbol"])
                o["f_sym"][d["symbol"]].append(d["freq_hz"])
    tracks = []
    for k in sorted(obs):
        o = obs[k]
        entry = {"track": k, "frames": o["n"], "freq_hz": float(np.median(o["f"]))}
        entry.update(mod.track_evidence(o, ids, fps=fps, row_time_s=tr, eps_max=eps_max))
        entry["level"] = float(np.median(o["level"]))
        tracks.append(entry)
    return tracks


def _check_frequencies(frames, freqs, tr, msgs, n_bright_rejected, n_frames):
    f = np.array([d["freq_hz"] for fr in frames for d in fr["leds"]])
    fs = np.asarray(freqs)
    if f.size == 0:
        if n_bright_rejected >= max(1, n_frames // 2):
            _warn(
                msgs,
                f"bright regions were found but none showed bands at the expected frequencies {list(freqs)} Hz "
                f"with row_time_s={tr:g} s: check row_time_s, readout_axis and the frequencies",
            )
        return
    rel = np.abs(f[:, None] / fs[None, :] - 1).min(axis=1)
    off = rel > 0.15
    if off.mean() > 0.3:
        nus = f * tr
        t_fit, frac = row_time_from_lines(nus, fs)
        _warn(
            msgs,
            f"{off.mean():.0%} of LED regions show band frequencies (median {np.median(f[off]):.0f} Hz) "
            f"more than 15% from the expected {list(freqs)} Hz with row_time_s={tr:g} s: row_time_s or the "
            f"frequencies are probably wrong (the bands fit row_time_s ~ {t_fit:.4g} s)",
        )


def _estimate_row_time(rec, frames_iter, freqs, min_led_px, msgs):
    """Row time from the bands of the first frames when the recording does not give it."""
    from .frame import measure_regions
    from .frequency import frequency_grid, pad_batch, peak_frequency
    from .regions import prepare

    buffered, nus = [], []
    t_min, t_max = 2e-6, 2e-4
    for i, img in frames_iter:
        buffered.append((i, img))
        if isinstance(img, Exception):
            continue
        gray, scale = prepare(img, rec.readout_axis)
        items, _, _ = measure_regions(gray, min(1 / (2 * min(freqs) * t_min), gray.shape[0] / 8), min_led_px, scale)
        if items:
            T, Y, W = pad_batch(items)
            nu, rss, rss0, amp, _ = peak_frequency(T, Y, W, frequency_grid(min(freqs) * t_min, 0.5, T.shape[1], 2.0))
            nus += list(nu[amp > 0.05])
        if len(buffered) >= 10:
            break
    if not nus:
        raise ValueError(f"{rec.path}: row_time_s unknown and no banded LED found in the first frames to estimate it")
    t, frac = row_time_from_lines(nus, freqs, (t_min, t_max))
    _warn(
        msgs,
        f"row_time_s not given: estimated {t:.4g} s from the bands of {len(nus)} regions "
        f"({frac:.0%} consistent with {list(freqs)} Hz)",
    )
    return t, buffered

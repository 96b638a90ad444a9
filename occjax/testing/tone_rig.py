"""The 5-tone beacon rig photographed once (a far / small-LED tone scene), rendered with
:mod:`occjax.testing.stripes` and decoded by ``decode_recording``: the one builder of
``tests/test_decode_tone_short.py`` and ``scripts/decode_tone_short_study.py``.

Five beacons at fixed image positions (1040 x 600 frame, read-out along rows), each off its
nominal tone by N(0, 0.4 %) with a random phase; the decoder gets only the pixels and the
recording's metadata (line time, exposure, read-out axis, the map's tones).
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

try:
    from .stripes import Led, render
except ImportError:  # loaded by file by the study (its ``--code`` runs another checkout's occjax)
    from _stripes import Led, render  # type: ignore[no-redef]

TR_LUMIA = 21.035e-6  # Nokia Lumia 1020 line time (s)
TONES5 = (2000.0, 2500.0, 3000.0, 3500.0, 4000.0)
XY = ((200.0, 160.0), (520.0, 170.0), (840.0, 150.0), (330.0, 440.0), (700.0, 450.0))
SHAPE = (600, 1040)  # rows x cols of a row read-out frame (cols read-out: transposed)
# the rig's default photo: 1.5x clipped discs, gamma 2.2, JPEG 90, 100 us exposure, dark room
DEFAULTS = dict(row_time_s=TR_LUMIA, exposure_s=1e-4, brightness=1.5, gamma=2.2, jpeg_quality=90, background=0.01)


def radius_for_periods(periods: float, tones=TONES5, row_time_s: float = TR_LUMIA) -> float:
    """Disc radius (px) that holds ``periods`` periods of the lowest tone across it: ``periods / (2 f_min t_r)``."""
    return periods / (2 * min(tones) * row_time_s)


def rig_leds(radius: float, seed: int, tones=TONES5, *, brightness: float = 1.5, readout: str = "rows"):
    """The rig's LEDs (:class:`Led`), tone i off its nominal by N(0, 0.4 %), phase U(0, 1); the
    draws from ``default_rng(seed)``. Column read-out: centres transposed (the same layout along
    the lines)."""
    rng = np.random.default_rng(seed)
    leds = [
        Led(c, radius, brightness=brightness, freq_hz=f * (1 + rng.normal(0, 0.004)), phase=rng.uniform())
        for c, f in zip(XY, tones, strict=False)
    ]
    if readout == "cols":
        for led in leds:
            led.center = (led.center[1], led.center[0])
    return leds


def render_rig(leds, seed: int, **kw) -> np.ndarray:
    """One photo of ``leds``: :func:`stripes.render` with :data:`DEFAULTS` updated by ``kw``
    (``brightness`` and ``tones`` are the LEDs'; ``readout="cols"`` gives a 600 x 1040 frame)."""
    opts = {k: v for k, v in (DEFAULTS | kw).items() if k not in ("brightness", "tones")}
    shape = SHAPE if opts.get("readout", "rows") == "rows" else SHAPE[::-1]
    return render(shape, leds, seed=seed, **opts)


def rig_meta(img: np.ndarray, tones=TONES5, *, row_time_s: float = TR_LUMIA, exposure_s=None, readout: str = "rows"):
    """Recording metadata of one rig photo: camera size, line time (and exposure if given), read-out
    axis, ``scheme: tone`` and the map (LED k at (0.5 k, 0, 2) m with tone k)."""
    cam = {"width": int(img.shape[1]), "height": int(img.shape[0]), "row_time_s": row_time_s}
    if exposure_s is not None:
        cam["exposure_s"] = exposure_s
    return {
        "camera": cam,
        "readout_axis": readout,
        "modulation": {"scheme": "tone"},
        "leds": [{"id": k, "position_m": [0.5 * k, 0.0, 2.0], "tone_hz": f} for k, f in enumerate(tones)],
    }


def label(o) -> int | None:
    """A region's label in its frame's assignment: its best option (an ID or None), whatever its
    confidence (the reported ``id`` is the label where the confidence reaches 0.99)."""
    if o is None or not o.get("alternatives"):
        return None if o is None else o["id"]
    return o["alternatives"][0][0]


def decode_rig(img, leds, meta, workdir: Path, name: str, *, min_led_px=None, match_px: float = 2.0):
    """Decode one rig photo (``decode_recording``, warnings silenced) and match each LED to the
    region whose centre lies within ``match_px`` of its true centre. Returns per LED a dict:
    true index, ``region`` (the region's dict or None), ``id`` (reported), ``label``, ``confidence``."""
    from occjax.decode import decode_recording
    from occjax.io import read_recording, write_recording

    rec = read_recording(write_recording(Path(workdir) / name, meta, [img]))
    kw = {} if min_led_px is None else {"min_led_px": min_led_px}
    with warnings.catch_warnings():  # (short records' band frequencies are off: the decoder may warn)
        warnings.simplefilter("ignore")
        res = decode_recording(rec, **kw)
    regions = res.frames[0]["leds"]
    out = []
    for k, led in enumerate(leds):
        d = [np.hypot(o["center_px"][0] - led.center[0], o["center_px"][1] - led.center[1]) for o in regions]
        o = regions[int(np.argmin(d))] if d and min(d) < match_px else None
        out.append({"true": k, "region": o, "id": None if o is None else o["id"], "label": label(o),
                    "confidence": None if o is None else o.get("confidence")})  # fmt: skip
    return out

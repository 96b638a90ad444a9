"""The Luxapose chandelier (``../shared/real/luxapose-chandelier0/``, see its README: 4 tone
beacons, Nokia Lumia 1020, 7712x4352 JPEG read out along columns) as an occjax recording."""

from __future__ import annotations

INCH = 0.0254  # m
BEACONS = [(2000.0, 31.75, -19.25), (3000.0, 6.25, 28.50), (4000.0, -7.00, -9.00), (5000.0, -42.00, -13.00)]
"""(tone Hz, x inch, y inch) of each beacon, in the ceiling plane."""


def chandelier_meta(frames: list[str]) -> dict:
    """meta.json of a recording whose frames are the given photo paths (absolute, not copied)."""
    return {
        "format": "occjax-recording/1",
        "camera": {"width": 4352, "height": 7712, "fx": 5620.0},
        "row_time_s": 21.035e-6,  # the Lumia 1020's line time (s)
        "readout_axis": "cols",
        "modulation": {"scheme": "tone"},
        "leds": [
            {"id": i, "position_m": [x * INCH, y * INCH, 0.0], "tone_hz": f} for i, (f, x, y) in enumerate(BEACONS)
        ],
        "frames": list(frames),
    }

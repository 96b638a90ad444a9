"""Real photographs: the Luxapose chandelier (4 tone beacons, Nokia Lumia 1020, 7712x4352 JPEG).

``../shared/real/luxapose-chandelier0/`` (see its README) holds two photos; they are not a
recording, so one is built here around each photo (referenced by absolute path, not copied).
Which blob is which beacon is settled by the stripe frequencies and the geometry (below): the
4 beacons at the image positions listed, and in each photo a small banded reflection of the
5 kHz beacon, which must never claim the beacon's ID.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from occjax.decode import decode_recording
from occjax.io import read_recording
from occjax.testing.luxapose import BEACONS, chandelier_meta

ROOT = Path(__file__).resolve().parent.parent
PHOTOS = ROOT.parent / "shared" / "real" / "luxapose-chandelier0"

# image centre (x, y px) of each beacon (index into BEACONS) and of the reflection of the 5 kHz one,
# by inspection of the photos: the four bright 38-41 px discs, and the small banded patch whose
# stripes carry 5 kHz (photo 1: a 57 x 6.5 px streak above the beacons, photo 2: a 14 px spot)
TRUTH = {
    "2013-05-11--02-08-21-25.jpg": {
        "beacons": {0: (2514, 4345), 1: (3138, 4041), 2: (2655, 3864), 3: (2607, 3411)},
        "reflection": (2604, 2724),
    },
    "2013-05-11--02-23-04-38.jpg": {
        "beacons": {0: (2078, 3277), 1: (2019, 2690), 2: (1998, 3178), 3: (1896, 3267)},
        "reflection": (2409, 3055),
    },
}

pytestmark = pytest.mark.skipif(not PHOTOS.is_dir(), reason=f"{PHOTOS} not available")


def _recording(tmp: Path, name: str) -> Path:
    rec = tmp / name.removesuffix(".jpg")
    rec.mkdir()
    meta = chandelier_meta([str(PHOTOS / name)])
    (rec / "meta.json").write_text(json.dumps(meta))
    return rec


@pytest.fixture(scope="module", params=sorted(TRUTH))
def decoded(request, tmp_path_factory):
    name = request.param
    res = decode_recording(read_recording(_recording(tmp_path_factory.mktemp("real"), name)))
    return name, res


def _nearest(leds, xy):
    d = [np.hypot(o["center_px"][0] - xy[0], o["center_px"][1] - xy[1]) for o in leds]
    return leds[int(np.argmin(d))], min(d)


def test_every_beacon_right(decoded):
    name, res = decoded
    (fr,) = res.frames
    for idx, xy in TRUTH[name]["beacons"].items():
        o, dist = _nearest(fr["leds"], xy)
        assert dist < 3.0, (name, idx, dist)
        assert o["id"] == idx, (name, idx, o)
        assert abs(o["freq_hz"] / BEACONS[idx][0] - 1) < 0.03
        assert o["alternatives"][0][0] == idx and o["alternatives"][0][1] == 0.0
        assert o["confidence"] >= 0.99


def test_no_id_claimed_twice(decoded):
    name, res = decoded
    (fr,) = res.frames
    ids = [o["id"] for o in fr["leds"] if o["id"] is not None]
    assert len(ids) == len(set(ids)) == 4, ids
    tids = [t["id"] for t in res.tracks if t["id"] is not None]
    assert sorted(tids) == [0, 1, 2, 3]


def test_reflection_reported_not_claimed(decoded):
    name, res = decoded
    (fr,) = res.frames
    o, dist = _nearest(fr["leds"], TRUTH[name]["reflection"])
    assert dist < 3.0
    assert abs(o["freq_hz"] / 5000.0 - 1) < 0.03  # it does carry the 5 kHz tone ...
    assert o["id"] is None and o.get("reflection_of") == 3  # ... but is reported as its reflection
    (t,) = [t for t in res.tracks if t["track"] == o["track"]]
    assert t["id"] is None and t["status"] == "reflection" and t["reflection_of"] == 3

"""Shared fixtures: the shipped default recording and cheap variants of it."""

import json
import os
from pathlib import Path

import pytest

# no background loading of stored programs (occjax.compiled.prefetch) in the tests: several count
# the compilations of the whole process, which a prefetch left running by an earlier test's
# locate or fit would add to; tests/test_compiled.py turns it on where it tests it
os.environ.setdefault("OCCJAX_PREFETCH", "0")
# nor the programs shipped with occjax (occjax.shipped): the tests that count what a fresh cache
# traces and compiles mean occjax's own export path; tests/test_shipped.py turns them on
os.environ.setdefault("OCCJAX_SHIPPED", "0")

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_REC = ROOT / "datasets" / "default"


@pytest.fixture(scope="session")
def default_rec():
    return DEFAULT_REC


@pytest.fixture(scope="module")
def rec(default_rec):
    """The shipped default recording, read (occjax.io.Recording); one per test module."""
    from occjax.io import read_recording

    return read_recording(default_rec)


@pytest.fixture(scope="module")
def decoded(rec):
    """decode_recording of :func:`rec`; one per test module (a module may define its own)."""
    from occjax.decode import decode_recording

    return decode_recording(rec)


@pytest.fixture(scope="module")
def tilted(tmp_path_factory):
    """(recording, decode_recording) of ten tone-calibration frames: two held poses tilted up to
    25 deg under a 3 x 3 grid of tone LEDs (the image measures f); one per test module."""
    from occjax.decode import decode_recording
    from occjax.io import read_recording
    from occjax.sim.scenarios import get_scenario
    from occjax.sim.simulation import Simulation

    p = tmp_path_factory.mktemp("tilted") / "rec"
    Simulation(get_scenario("tone-calibration"), 10, 7, jpeg_in_render=False).write(p)
    rec = read_recording(p)
    return rec, decode_recording(rec)


def make_variant(src: Path, dst: Path, n_frames: int | None = None, **meta_over) -> Path:
    """A recording sharing ``src``'s frame files (absolute paths), optionally truncated/edited."""
    meta = json.loads((src / "meta.json").read_text())
    fr = meta["frames"]
    names = [fr["pattern"] % i for i in range(fr["count"])]
    if n_frames is not None:
        names = names[:n_frames]
    meta["frames"] = [str((src / n).resolve()) for n in names]
    meta.update(meta_over)
    dst.mkdir(parents=True)
    (dst / "meta.json").write_text(json.dumps(meta))
    for extra in ("imu.csv", "truth.csv"):
        if (src / extra).is_file():
            lines = (src / extra).read_text().splitlines()
            keep = lines if n_frames is None else lines[: n_frames + 1]
            (dst / extra).write_text("\n".join(keep) + "\n")
    return dst

"""occjax fit: outputs, failures recorded, resume after kill -9 gives the same result, processes, Dask."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import make_variant

from occjax.fit import fit, recording_key


@pytest.fixture(scope="module")
def recs(default_rec, tmp_path_factory):
    base = tmp_path_factory.mktemp("recs")
    good = [make_variant(default_rec, base / f"r{k}", 14 + k) for k in range(3)]
    bad = base / "broken"
    bad.mkdir()
    (bad / "meta.json").write_text('{"format": "occjax-recording/1"}')
    return good, bad


def _frames_csv(out):
    return (out / "frames.csv").read_text()


def test_fit_outputs_and_failed_recording(recs, tmp_path):
    good, bad = recs
    out = tmp_path / "run"
    s = fit([str(good[0]), str(bad)], str(out), progress=False)
    assert s["n_recordings"] == 2 and s["n_failed_recordings"] == 1
    failed = [r for r in s["recordings"] if r["status"] == "failed"][0]
    assert "camera" in failed["reason"]  # the reader's message names the missing field
    assert s["n_frames"] == 14 and s["n_frames_ok"] == 14 and s["error_m"]["median"] < 0.03
    folder = out / "recordings" / recording_key(good[0])
    for name in ("summary.json", "frames.csv", "frames.npz", "trajectory.png", "error_cdf.png"):
        assert (folder / name).is_file(), name
    npz = np.load(folder / "frames.npz")
    assert npz["x_m"].shape == (14,) and np.isfinite(npz["error_m"]).all()
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["versions"]["jax"] and len(manifest["inputs"]) == 2
    assert (out / "figures" / "error_cdf.png").is_file() and (out / "figures" / "residuals.png").is_file()
    # restart: nothing is redone, same result
    before = _frames_csv(out)
    s2 = fit([str(good[0]), str(bad)], str(out), progress=False)
    assert json.loads((out / "manifest.json").read_text())["skipped_already_done"] == [str(good[0]), str(bad)]
    assert s2 == s and _frames_csv(out) == before
    # other settings are a different result: redone
    fit([str(good[0])], str(out), progress=False, method="paper")
    assert json.loads((out / "manifest.json").read_text())["skipped_already_done"] == []


def test_kill_minus_9_then_resume_gives_the_same_result(recs, tmp_path):
    good, _ = recs
    ref = tmp_path / "ref"
    fit([str(p) for p in good], str(ref), progress=False)
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "occjax", "fit", *map(str, good), "--out", str(out), "--no-progress"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    first = out / "recordings" / recording_key(good[0]) / "summary.json"
    deadline = time.time() + 240
    while not first.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert first.exists(), "the first recording never finished"
    done_before = sorted(p.name for p in (out / "recordings").iterdir() if not p.name.startswith("."))
    assert len(done_before) < 3, "killed too late to test anything"
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert not [p for p in (out / "recordings").iterdir() if p.name.startswith(".")]
    assert _frames_csv(out) == _frames_csv(ref)
    assert json.loads((out / "summary.json").read_text()) == json.loads((ref / "summary.json").read_text())


def test_process_pool_and_dask_agree_with_serial(recs, tmp_path):
    good, _ = recs
    serial = tmp_path / "serial"
    fit([str(p) for p in good[:2]], str(serial), progress=False)
    pool = tmp_path / "pool"
    fit([str(p) for p in good[:2]], str(pool), jobs=2, progress=False)
    assert _frames_csv(pool) == _frames_csv(serial)
    pytest.importorskip("dask.distributed")
    dask_out = tmp_path / "dask"
    fit([str(good[0])], str(dask_out), executor="dask", jobs=1, progress=False)
    fit([str(good[0])], str(serial / "one"), progress=False)
    assert _frames_csv(dask_out) == _frames_csv(serial / "one")


def test_glob_and_folder_inputs(recs, tmp_path):
    from occjax.fit import expand_inputs

    good, bad = recs
    parent = good[0].parent
    assert expand_inputs([str(parent)]) == sorted(
        [*good, bad][:0] + [p for p in parent.iterdir() if (p / "meta.json").is_file()]
    )
    assert expand_inputs([str(parent / "r*")]) == good
    with pytest.raises(ValueError):
        fit([], str(tmp_path / "x"))

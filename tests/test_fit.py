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
    # restart: the successful recording is not redone, the failed one is tried again; same result
    before = _frames_csv(out)
    s2 = fit([str(good[0]), str(bad)], str(out), progress=False)
    assert json.loads((out / "manifest.json").read_text())["skipped_already_done"] == [str(good[0])]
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


def test_cli_exit_status_3_with_a_failed_recording_also_with_json(recs, tmp_path, capsys):
    from occjax.cli import main

    good, bad = recs
    args = ["fit", str(good[0]), str(bad), "--out", str(tmp_path / "o"), "--no-progress"]
    assert main(args + ["--json"]) == 3
    assert json.loads(capsys.readouterr().out)["n_failed_recordings"] == 1
    assert main(args) == 3
    assert main(["fit", str(good[0]), "--out", str(tmp_path / "o"), "--no-progress", "--json"]) == 0


def test_dask_executor_without_dask_names_the_extra_and_writes_nothing(recs, tmp_path, monkeypatch, capsys):
    from occjax.cli import main
    from occjax.fit.runner import DASK_HINT

    monkeypatch.setitem(sys.modules, "dask", None)  # import dask -> ImportError, installed or not
    monkeypatch.setitem(sys.modules, "dask.distributed", None)
    out = tmp_path / "never"
    assert main(["fit", str(recs[0][0]), "--out", str(out), "--executor", "dask", "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert DASK_HINT in err and "Traceback" not in err
    assert not out.exists()
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    for doc in ("README.md", "docs/fit.md"):
        assert DASK_HINT in open(os.path.join(root, doc)).read(), doc


def test_a_failed_recording_is_tried_again(recs, tmp_path):
    import shutil

    rec = tmp_path / "flaky"
    shutil.copytree(recs[0][0], rec)
    truth = (rec / "truth.csv").read_text()
    (rec / "truth.csv").unlink()
    (rec / "truth.csv").mkdir()  # unreadable for a moment (same meta.json: same input fingerprint)
    out = tmp_path / "o"
    s = fit([str(rec)], str(out), progress=False)
    assert s["n_failed_recordings"] == 1 and "truth.csv" in s["recordings"][0]["reason"]
    (rec / "truth.csv").rmdir()
    (rec / "truth.csv").write_text(truth)
    s = fit([str(rec)], str(out), progress=False)
    assert s["n_failed_recordings"] == 0 and s["n_frames_ok"] == 14
    assert json.loads((out / "manifest.json").read_text())["skipped_already_done"] == []


def test_output_folder_lock_protects_a_running_fit(recs, tmp_path):
    from occjax.fit import OutputLockedError, RecordingStore

    out = tmp_path / "o"
    store = RecordingStore(out)
    busy = store.root / ".other-run.tmp-123"  # the temporary folder of a run in progress
    busy.mkdir()
    with store.lock():
        with pytest.raises(OutputLockedError, match=f"pid {os.getpid()}"):
            fit([str(recs[0][0])], str(out), progress=False)
        assert busy.is_dir()  # not removed under the running fit's feet
    fit([str(recs[0][0])], str(out), progress=False)  # lock released: runs, and clears the leftover
    assert not busy.exists()


def test_stale_figures_removed_stages_reported_integer_columns(recs, tmp_path):
    import shutil

    from occjax.fit import run_recording

    notruth = tmp_path / "notruth"
    shutil.copytree(recs[0][0], notruth)
    (notruth / "truth.csv").unlink()
    out = tmp_path / "o"
    fit([str(recs[0][0])], str(out), progress=False)
    assert (out / "figures" / "error_cdf.png").is_file()
    fit([str(notruth)], str(out), progress=False)  # no truth: no error CDF, and the old one is gone
    assert not (out / "figures" / "error_cdf.png").exists() and (out / "figures" / "residuals.png").is_file()
    stages = []
    run_recording(str(recs[0][0]), str(tmp_path / "o2"), {}, stage=stages.append)
    assert stages == ["decoding", "solving", "figures"]
    npz = np.load(out / "recordings" / recording_key(notruth) / "frames.npz")
    assert npz["frame"].dtype == np.int64 and npz["n_leds"].dtype == np.int64
    assert npz["frame"].tolist() == list(range(14))


def test_no_figures_never_imports_matplotlib_and_removes_stale_run_figures(recs, tmp_path, monkeypatch):
    import sys

    out = tmp_path / "o"
    with monkeypatch.context() as m:
        m.setitem(sys.modules, "occjax.fit.figures", None)  # any import of the figures module raises
        s = fit([str(recs[0][0])], str(out), progress=False, figures=False)
    assert s["n_frames_ok"] == 14 and (out / "frames.csv").is_file()
    assert not list(out.rglob("*.png"))
    fit([str(recs[0][0])], str(out), progress=False)  # the recording is done; the run figures are drawn
    assert (out / "figures" / "residuals.png").is_file()
    fit([str(recs[0][0])], str(out), progress=False, figures=False)
    assert not list((out / "figures").glob("*.png"))  # they described the earlier run's results


def test_parquet_next_to_csv(recs, tmp_path):
    pq = pytest.importorskip("pyarrow.parquet")
    import csv

    out = tmp_path / "o"
    fit([str(recs[0][0])], str(out), progress=False)
    for folder in (out, out / "recordings" / recording_key(recs[0][0])):
        table = pq.read_table(folder / "frames.parquet").to_pylist()
        rows = list(csv.DictReader(open(folder / "frames.csv")))
        assert len(table) == len(rows) == 14
        assert [t["frame"] for t in table] == [int(r["frame"]) for r in rows]
        assert all(abs(t["x_m"] - float(r["x_m"])) < 1e-8 for t, r in zip(table, rows, strict=True))
        assert list(table[0]) == list(rows[0])  # every column, typed: times float, reasons text
        assert all(isinstance(t["t_s"], float) and isinstance(t["status"], str) for t in table)


def test_worker_cores_one_core_each_or_none(monkeypatch):
    from occjax.fit import runner

    monkeypatch.setattr(runner.os, "sched_getaffinity", lambda pid: {0, 2, 5}, raising=False)
    assert runner.worker_cores(2) == [{0}, {2}]
    assert runner.worker_cores(3) == [{0}, {2}, {5}]
    assert runner.worker_cores(4) == [None] * 4  # more workers than cores: the OS schedules

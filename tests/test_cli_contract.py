"""The command line's contract: exit statuses with reasons, help texts, output formats, messages
that name the CLI's own flags, progress on stderr; the package's lazy, documented Python API."""

from __future__ import annotations

import argparse
import json
import os
import pydoc
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import make_variant

from occjax.cli import EXIT_NO_RESULT, build_parser, main


def _actions(parser, path=()):
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            for name, sub in a.choices.items():
                yield from _actions(sub, (*path, name))
        elif not isinstance(a, argparse._HelpAction | argparse._VersionAction):
            yield path, a


def test_every_argument_has_help_and_the_description_is_whole():
    parser = build_parser()
    missing = [f"{' '.join(p)} {a.dest}" for p, a in _actions(parser) if not a.help]
    assert not missing, missing
    text = parser.format_help()
    assert "attitude and focal length with uncertainties." in text and "exit status:" in text
    for cmd in ("decode", "locate"):
        sub = parser._subparsers._group_actions[0].choices[cmd]
        assert "Exit status 3" in sub.description


def _missing_frames(src, dst, n, missing):
    rec = make_variant(src, dst, n)
    meta = json.loads((rec / "meta.json").read_text())
    for k in missing:
        meta["frames"][k] = str(dst / f"gone_{k}.png")
    (rec / "meta.json").write_text(json.dumps(meta))
    return rec


def test_decode_and_locate_exit_3_when_every_frame_is_missing(default_rec, tmp_path, capsys):
    rec = _missing_frames(default_rec, tmp_path / "gone", 3, range(3))
    assert main(["decode", str(rec)]) == EXIT_NO_RESULT
    err = capsys.readouterr().err
    assert "nothing decoded: all 3 frame(s)" in err and "missing or unreadable" in err
    assert main(["locate", str(rec), "--json", "--no-progress"]) == EXIT_NO_RESULT
    out = capsys.readouterr()
    assert json.loads(out.out)["format"] == "occjax-locate/1"
    assert "nothing located: all 3 frame(s)" in out.err


def test_a_lost_frame_in_a_one_packet_recording_is_explained(default_rec, tmp_path, capsys):
    """12 frames = one 12-symbol packet: with frame 5 missing no ID can be decided; the exit
    status says so and every track says why. The same 12 frames complete decode (exit 0)."""
    full = make_variant(default_rec, tmp_path / "full", 12)
    assert main(["decode", str(full), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["format"] == "occjax-decode/1" and sorted(t["id"] for t in doc["tracks"]) == [1, 7, 13, 20]
    assert all(t["reason"] is None for t in doc["tracks"])
    rec = _missing_frames(default_rec, tmp_path / "lost", 12, [5])
    assert main(["decode", str(rec), "--json"]) == EXIT_NO_RESULT
    out = capsys.readouterr()
    doc = json.loads(out.out)
    assert doc["format"] == "occjax-decode/1" and len(doc["tracks"]) == 4
    for t in doc["tracks"]:
        assert t["id"] is None and t["status"] == "insufficient"
        assert "11 symbol(s) observed" in t["reason"] and "a packet has 12" in t["reason"]
        assert "1 frame(s) skipped" in t["reason"]
    assert "no LED ID decoded" in out.err and "insufficient" in out.err
    assert main(["decode", str(rec)]) == EXIT_NO_RESULT  # the table says it too
    assert "track 0: no ID: insufficient" in capsys.readouterr().out


def test_locate_reports_progress_on_stderr_and_a_format_key(default_rec, tmp_path, capsys):
    rec = make_variant(default_rec, tmp_path / "short", 12)
    assert main(["locate", str(rec), "--json"]) == 0
    out = capsys.readouterr()
    doc = json.loads(out.out)
    assert doc["format"] == "occjax-locate/1" and doc["summary"]["n_ok"] == 12
    assert all(t["reason"] is None for t in doc["summary"]["tracks"])
    assert "decoding 12 frames" in out.err and "solving 12 frames" in out.err and "solved 12 frames:" in out.err
    assert main(["locate", str(rec), "--json", "--no-progress"]) == 0
    assert capsys.readouterr().err == ""


def test_simulate_refuses_an_existing_folder_with_the_cli_flag(tmp_path, capsys):
    (tmp_path / "rec").mkdir()
    assert main(["simulate", "--frames", "2", "--out", str(tmp_path / "rec")]) == 1
    err = capsys.readouterr().err
    assert "exists: pass --overwrite to replace it" in err and "overwrite=True" not in err


def test_import_occjax_is_lazy_and_its_jax_settings_are_documented():
    code = (
        "import sys, json, occjax\n"
        "before = sorted(m for m in ('jax', 'cv2', 'numpy', 'scipy') if m in sys.modules)\n"
        "settings0 = occjax.jax_settings()\n"
        "import jax\n"
        "print(json.dumps([before, settings0, occjax.jax_settings(), str(jax.numpy.ones(1).dtype),\n"
        "    [n for n in occjax.__all__ if getattr(occjax, n) is None]]))\n"
    )
    env = {**os.environ, "OCCJAX_JAX_CACHE": ""}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    before, s0, s1, dtype, unresolved = json.loads(out.stdout)
    assert before == [] and s0 == {} and unresolved == []
    assert s1 == {"jax_enable_x64": True} and dtype == "float64"  # cache off by the environment
    env["OCCJAX_X64"] = "0"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    assert json.loads(out.stdout)[2:4] == [{}, "float32"]


def test_package_exports_and_recording_attributes_are_documented():
    import occjax
    from occjax.io import Recording, read_recording
    from occjax.locate import locate_recording

    assert occjax.read_recording is read_recording and occjax.locate_recording is locate_recording
    assert {"read_recording", "decode_recording", "locate_recording", "fit_recordings", "Simulation"} <= set(
        occjax.__all__
    )
    assert set(occjax.__all__) <= set(dir(occjax))
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        occjax.nope  # noqa: B018
    doc = pydoc.render_doc(Recording)
    for attr in ("imu:", "truth:", "camera:", "row_time_s", "readout_axis", "leds:"):
        assert attr in doc, attr
    assert "jax_enable_x64" in occjax.__doc__ and "OCCJAX_JAX_CACHE" in occjax.__doc__


def test_solvers_warn_when_the_principal_point_is_not_given():
    import inspect
    import warnings

    from occjax.geometry import solve

    assert inspect.signature(solve.problem).parameters["cx"].default is None
    with pytest.warns(UserWarning, match=r"cx, cy not given: .* \(0, 0\), the image corner"):
        assert solve._principal_point(None, None) == (0.0, 0.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert solve._principal_point(399.5, 299.5) == (399.5, 299.5)


def test_no_export_is_shadowed_by_a_subpackage():
    """Importing a subpackage sets the package attribute of that name: an export named like a
    subpackage (occjax.fit) would turn into the module once anything imports it."""
    import pkgutil

    import occjax
    import occjax.fit  # noqa: F401  (the clash this guards against)

    subs = {m.name for m in pkgutil.iter_modules(occjax.__path__)}
    assert not subs & set(occjax._EXPORTS), subs & set(occjax._EXPORTS)
    assert callable(occjax.fit_recordings) and occjax.fit_recordings is occjax.fit.fit


def test_study_lists_its_choices_and_reports_each_study_on_stderr(tmp_path, capsys):
    from occjax.study import STUDIES

    with pytest.raises(SystemExit) as e:
        main(["study", "--out", str(tmp_path / "x"), "--only", "nonsense"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert all(name in err for name in STUDIES)  # the refusal lists the choices
    assert main(["study", "--out", str(tmp_path / "s"), "--quick", "--only", "degeneracy"]) == 0
    out = capsys.readouterr()
    assert "study 1/1: degeneracy" in out.err and "study degeneracy:" in out.err  # start, and end with duration
    assert "wrote" in out.out and (tmp_path / "s" / "degeneracy.png").is_file()


def test_the_readme_quick_start_demo_runs_and_names_how_to_regenerate_its_recording(tmp_path, capsys):
    """README's first command, `occjax demo`: the shipped recording is located (exit 0); without
    it the error gives the README's regeneration command."""
    from occjax.cli.demo import REGENERATE

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    assert "python3 -m pip install -e . && occjax demo" in readme and f"`{REGENERATE}`" in readme
    assert main(["demo"]) == 0
    out = capsys.readouterr().out
    import re

    n_ok = int(re.search(r"(\d+)/36 frames located", out).group(1))
    assert n_ok >= 30 and "position error vs truth" in out
    assert main(["demo", "--recording", str(tmp_path)]) == 1
    assert REGENERATE in capsys.readouterr().err

"""Start-up guard (issue 15): the command line's parser and the ``locate`` path do not import the heavy
optional dependencies they do not use. Each check runs in a fresh interpreter and reads ``sys.modules``."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PARSER_FREE = ("jax", "scipy", "equinox", "optimistix", "cv2", "matplotlib", "emcee", "serial", "occjax.sim")
LOCATE_FREE = ("matplotlib", "emcee", "serial", "scipy.stats", "occjax.sim.render", "occjax.fit.figures")


def _imported(code: str, names) -> dict[str, bool]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    probe = f"{code}\nimport json, sys\nprint(json.dumps({{m: m in sys.modules for m in {list(names)!r}}}))"
    out = subprocess.run([sys.executable, "-c", probe], env=env, cwd=ROOT, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_the_parser_and_help_import_no_heavy_dependency():
    got = _imported(
        "from occjax.cli import build_parser\np = build_parser()\np.format_help()\n"
        "import contextlib, io\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    try: p.parse_args(['locate', '--help'])\n"
        "    except SystemExit: pass",
        PARSER_FREE,
    )
    assert not any(got.values()), {m: v for m, v in got.items() if v}


def test_simulate_scenario_choices_still_checked_and_listed(capsys):
    from occjax.cli import main
    from occjax.sim.scenarios import SCENARIOS

    assert main(["simulate", "--scenario", "paper-table3", "--list"]) == 0
    try:
        main(["simulate", "--scenario", "no-such-scenario", "--out", "unused"])
        raise AssertionError("an unknown scenario was accepted")
    except SystemExit as exc:
        assert exc.code == 2
    assert "paper-table3" in capsys.readouterr().err
    try:
        main(["simulate", "--help"])
    except SystemExit:
        pass
    listed = "".join(capsys.readouterr().out.split())  # the help, wrapped lines joined
    assert all(name in listed for name in SCENARIOS)


def test_the_locate_path_imports_no_plotting_sampling_or_serial_module():
    got = _imported("import occjax.cli.locate, occjax.locate, occjax.decode, occjax.io, occjax.compiled", LOCATE_FREE)
    assert not any(got.values()), {m: v for m, v in got.items() if v}

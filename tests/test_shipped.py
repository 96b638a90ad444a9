"""occjax.shipped: the compiled programs shipped with occjax are current, and with them a fresh
process (empty export and JAX caches) compiles none of occjax's programs."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from occjax import shipped

ROOT = Path(__file__).resolve().parent.parent
REBUILD = "python scripts/build_shipped_programs.py"


def test_shipped_programs_are_current():
    """Fails when a source file a shipped program depends on changed since the build (or its
    module's imports did, or a file is missing): nobody ships out-of-date programs."""
    problems = shipped.problems()
    assert not problems, f"shipped programs are stale; rebuild them with `{REBUILD}`:\n" + "\n".join(problems)


def test_shipped_programs_stay_small():
    files = [p for p in shipped.SHIPPED.rglob("*") if p.is_file()]
    assert 0 < sum(p.stat().st_size for p in files) < 10e6
    programs = shipped.manifest()["programs"].values()
    assert {e["label"] for e in programs} >= {"geometry.solve_batch", "geometry.recording.levenberg_marquardt"}


def test_source_closure_covers_the_imports_of_a_module():
    deps = shipped.source_closure("occjax.geometry.recording")
    assert "occjax/geometry/recording.py" in deps and "occjax/compiled.py" in deps
    assert "occjax/geometry/__init__.py" in deps and "occjax/__init__.py" in deps
    assert not [d for d in deps if d.startswith(("occjax/decode/", "occjax/sim/"))], deps


def test_guard_rejects_another_host_or_version(monkeypatch):
    """The guard is exact: another CPU feature set or library version and nothing is used."""
    m = shipped.manifest()
    if m["guard"] != shipped.guard():
        pytest.skip("the shipped programs were built for another host or library versions")
    shipped.usable.cache_clear()
    try:
        assert shipped.usable() or not shipped.enabled()
        for patch in ({"host_cpu": m["guard"]["host_cpu"] + " avx512f"}, {"versions": {"jax": "0.0"}}):
            monkeypatch.setattr(shipped, "guard", lambda patch=patch: {**m["guard"], **patch})
            shipped.usable.cache_clear()
            assert not shipped.usable()
        monkeypatch.setattr(shipped, "guard", lambda: {**m["guard"], "host_cpu": None})
        shipped.usable.cache_clear()
        assert not shipped.usable()  # unknown CPU features: never
    finally:
        shipped.usable.cache_clear()


_CHILD = r"""
import json, sys
import jax
import occjax
from jax._src import compiler
counts = {"misses": [], "compiles": 0}
miss = compiler.log_persistent_cache_miss
def noted(name, key):
    counts["misses"].append(name)
    return miss(name, key)
compiler.log_persistent_cache_miss = noted
def duration(event, secs, **kw):
    if event == "/jax/core/compile/backend_compile_duration":
        counts["compiles"] += 1
jax.monitoring.register_event_duration_secs_listener(duration)
from occjax import compiled, shipped
if sys.argv[1] == "demo":
    from occjax.cli import main
    assert main(["demo"]) == 0
else:
    from occjax.decode import decode_recording
    from occjax.io import read_recording
    from occjax.locate import locate_recording
    rec = read_recording(sys.argv[2])
    res = json.loads(locate_recording(rec, decoded=decode_recording(rec)).to_json())
    counts["frames"] = res["frames"]
counts["stats"] = dict(compiled.STATS)
counts["shipped"] = dict(shipped.STATS)
print(json.dumps(counts))
"""


def _fresh_process(tmp_path, *args, **env):
    env = {
        **os.environ,
        "OCCJAX_JAX_CACHE": str(tmp_path / "xla"),
        "OCCJAX_EXPORT_CACHE": str(tmp_path / "export"),
        "OCCJAX_SHIPPED": "1",
        "PYTHONPATH": str(ROOT),
        **env,
    }
    r = subprocess.run([sys.executable, "-c", _CHILD, *args], capture_output=True, text=True, env=env, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


def _usable_here():
    if not shipped.manifest() or shipped.manifest()["guard"] != shipped.guard():
        pytest.skip("the shipped programs were built for another host or library versions")
    if shipped.problems():
        pytest.skip("stale shipped programs (test_shipped_programs_are_current fails)")


def test_fresh_demo_with_shipped_programs_compiles_nothing(tmp_path):
    """A fresh clone's first `occjax demo` (empty caches; the stored programs loaded in the
    background, as the command does): no exported program is traced, none of occjax's programs
    misses the persistent cache (every executable is a shipped one)."""
    _usable_here()
    out = _fresh_process(tmp_path, "demo", OCCJAX_PREFETCH="1")
    n = len(shipped.manifest()["programs"])
    assert out["stats"]["exported"] == 0 and out["shipped"]["installed"] == n, out
    assert "jit_call" not in out["misses"], out  # jit(call): an exported program's executable
    assert out["stats"]["prefetched"] + out["stats"]["loaded"] >= n, out


def test_shipped_programs_equal_their_trace(tmp_path, default_rec):
    """A fresh process's locate on the shipped programs, each traced again with this checkout's
    code and its StableHLO compared with the shipped one (OCCJAX_SHIPPED_VERIFY): all equal, and
    none of them compiles (the call path, without the background loading)."""
    _usable_here()
    got = _fresh_process(tmp_path, "locate", str(default_rec), OCCJAX_SHIPPED_VERIFY="1")
    n = len(shipped.manifest()["programs"])
    assert got["shipped"]["mismatch"] == 0 and got["shipped"]["verified"] == got["shipped"]["installed"] == n, got
    assert got["stats"]["exported"] == 0 and "jit_call" not in got["misses"], got


@pytest.mark.slow
def test_shipped_programs_give_the_fixes_of_compiled_ones(tmp_path, default_rec):
    """The default recording located with the shipped executables and with programs exported and
    compiled in a fresh process without them: every frame's output identical."""
    _usable_here()
    got = _fresh_process(tmp_path / "shipped", "locate", str(default_rec))
    ref = _fresh_process(tmp_path / "compiled", "locate", str(default_rec), OCCJAX_SHIPPED="0")
    assert got["stats"]["exported"] == 0 and ref["stats"]["exported"] >= len(shipped.manifest()["programs"])
    assert got["frames"] == ref["frames"]

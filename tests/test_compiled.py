"""occjax.compiled: programs stored by jax.export; a second process traces and compiles nothing."""

import contextlib
import json
import os
import subprocess
import sys
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from occjax import compiled
from occjax.compiled import exported_jit

COMPILE = "/jax/core/compile/backend_compile_duration"
TRACE = "/jax/core/compile/jaxpr_trace_duration"


@contextlib.contextmanager
def jax_events(*names):
    """The JAX duration events of ``names`` (default: XLA compilations) recorded in the block."""
    names = names or (COMPILE,)
    seen = []

    def listener(event, secs, **_):
        if event in names:
            seen.append(event)

    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        yield seen
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)


class _Cfg(NamedTuple):
    scale: float = 2.0


class _Out(eqx.Module):
    y: jax.Array
    parts: dict


def _f(x, w, config):
    return _Out(y=jnp.sin(x) * config.scale + w.sum(), parts={"b": x**2, "a": (w, jnp.cumsum(x))})


@pytest.fixture
def export_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("OCCJAX_EXPORT_CACHE", str(tmp_path / "export"))
    compiled._MEMORY.clear()
    compiled._PREFETCH.clear()
    return tmp_path / "export"


def test_exported_jit_equals_jit_and_reloads_from_disk(export_dir):
    f = exported_jit(_f, static_argnames=("config",), name="test._f")
    x, w = np.linspace(0, 1, 5), np.ones(3)
    ref = jax.jit(_f, static_argnames=("config",))(x, w, config=_Cfg(3.0))
    before = dict(compiled.STATS)
    got = f(x, w, config=_Cfg(3.0))
    assert compiled.STATS["exported"] == before["exported"] + 1 and len(list(export_dir.glob("*.jaxexport"))) == 1
    compiled._MEMORY.clear()  # as in a new process: the program comes from the file
    again = f(x, w, config=_Cfg(3.0))
    assert compiled.STATS["loaded"] == before["loaded"] + 1
    for out in (got, again):
        assert isinstance(out, _Out) and sorted(out.parts) == ["a", "b"]
        for a, b in zip(jax.tree_util.tree_leaves(out), jax.tree_util.tree_leaves(ref), strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    f(x, w, config=_Cfg(4.0))  # another static value, another program
    f(x[:4], w, config=_Cfg(3.0))  # another shape, another program
    assert len(list(export_dir.glob("*.jaxexport"))) == 3


def _step(x, w):
    return jnp.sin(x) * 0.5 + w.sum(), w * 2.0


def test_exported_jit_compiles_once_for_numpy_and_its_own_outputs(export_dir):
    """An exported program called first with NumPy inputs and then with its own outputs (committed
    jax.Arrays, as the recording model feeds its solver) is one XLA compilation, not two (the
    committed inputs' sharding annotations made a second lowering before), with the same numbers."""
    f = exported_jit(_step, name="test._step")
    x, w = np.linspace(0, 1, 5), np.ones(3)
    with jax_events() as compiles:
        y1, w1 = f(x, w)
        assert isinstance(y1, jax.Array) and y1.committed
        y2, w2 = f(y1, w1)  # its own outputs
        y3, _ = f(np.asarray(y1), jnp.asarray(w1))  # a mix
    assert len(compiles) == 1
    ref = jax.jit(_step)
    for a, b in zip((y2, w2), ref(*ref(x, w)), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    np.testing.assert_array_equal(np.asarray(y3), np.asarray(y2))


def test_prefetch_loads_the_stored_programs_before_their_first_call(export_dir, monkeypatch):
    """compiled.prefetch (a new process's stored programs, loaded in a background thread): the
    call that follows takes the prefetched program (no XLA compilation of its own), gives the
    same outputs, and a program never stored is not affected."""
    f = exported_jit(_f, static_argnames=("config",), name="test._f")
    x, w = np.linspace(0, 1, 5), np.ones(3)
    ref = f(x, w, config=_Cfg(3.0))
    compiled._MEMORY.clear()  # as in a new process
    assert compiled.prefetch() == 0  # off in the tests (conftest)
    monkeypatch.setenv("OCCJAX_PREFETCH", "1")
    assert compiled.prefetch() == 1
    for fut in list(compiled._PREFETCH.values()):
        fut.result()  # (the load itself compiles or reads the persistent cache)
    before = dict(compiled.STATS)
    with jax_events() as compiles:
        got = f(x, w, config=_Cfg(3.0))
    assert compiles == []
    assert compiled.STATS["prefetched"] == before["prefetched"] + 1 and compiled.STATS["loaded"] == before["loaded"]
    assert isinstance(got, _Out) and not compiled._PREFETCH
    for a, b in zip(jax.tree_util.tree_leaves(got), jax.tree_util.tree_leaves(ref), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    f(x[:4], w, config=_Cfg(3.0))  # another shape: exported as before
    assert compiled.STATS["exported"] == before["exported"] + 1


def test_prefetch_is_off_without_an_export_cache(monkeypatch):
    monkeypatch.setenv("OCCJAX_PREFETCH", "1")
    monkeypatch.setenv("OCCJAX_EXPORT_CACHE", "")
    assert compiled.prefetch() == 0


class _WithStatic(eqx.Module):
    y: jax.Array
    n: int = eqx.field(static=True)
    label: str = eqx.field(static=True)


def test_exported_jit_keeps_static_output_fields(export_dir):
    f = exported_jit(lambda x: _WithStatic(jnp.cumsum(x), x.shape[0], "cumsum"), name="test.static_fields")
    x = np.arange(4.0)
    for _ in range(2):  # exported, then (new process) loaded from the file
        out = f(x)
        assert isinstance(out, _WithStatic) and (out.n, out.label) == (4, "cumsum")
        np.testing.assert_array_equal(np.asarray(out.y), np.cumsum(x))
        compiled._MEMORY.clear()
    assert compiled.STATS["loaded"] >= 1


def test_exported_jit_under_transformations_uses_plain_jit(export_dir):
    f = exported_jit(_f, static_argnames=("config",), name="test._f_grad")
    x, w = np.linspace(0, 1, 5), np.ones(3)
    g = jax.grad(lambda x: f(x, w, config=_Cfg()).y.sum())(x)
    np.testing.assert_allclose(g, 2.0 * np.cos(x))
    assert not export_dir.exists()  # nothing was exported for a traced call


def _ops(x, A):  # the operations of the solvers: transcendentals, reductions, a LAPACK solve, a while loop
    y = jnp.sin(x) * jnp.exp(-x) + jnp.log1p(x * x) + jnp.arctan2(x, 1.0 + x) + jnp.arcsin(jnp.tanh(x))
    z = jnp.linalg.solve(A @ A.T + jnp.eye(A.shape[0]), y[: A.shape[0]])
    w = jax.lax.while_loop(lambda c: c[1] < 7, lambda c: (jnp.sqrt(c[0] * c[0] + 1.0) / 1.3, c[1] + 1), (y, 0))[0]
    return y, z, w, jnp.sum(y * w) / jnp.linalg.norm(z)


def test_compiler_options_give_the_same_bits_as_xla_defaults():
    """compiled.COMPILER_OPTIONS (XLA:CPU's LLVM-IR fusion emitters: the solvers compile in ~0.65x the
    CPU time) leave the numbers as XLA's defaults make them: bit for bit on the solvers' operations."""
    assert compiled.COMPILER_OPTIONS
    x = np.linspace(-3.0, 3.0, 97)
    A = np.random.default_rng(0).normal(size=(5, 5))
    with jax_events() as compiles:
        got = compiled.jit(_ops)(x, A)
        ref = jax.jit(_ops)(x, A)
    assert len(compiles) == 2  # two executables: the options took part in the compilation
    for a, b in zip(got, ref, strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_compiled_jit_under_transformations_uses_plain_jit():
    """JAX takes compiler options only on a top-level jit: inside jit, vmap and grad the plain one runs."""
    f = compiled.jit(lambda x: jnp.sum(jnp.sin(x) ** 2))
    x = np.linspace(0.0, 1.0, 4)
    np.testing.assert_allclose(jax.jit(jax.grad(f))(x), 2 * np.sin(x) * np.cos(x), rtol=1e-14)
    np.testing.assert_allclose(jax.vmap(f)(x[:, None]), np.sin(x) ** 2, rtol=1e-14)


def test_exported_jit_disabled_by_empty_env(monkeypatch):
    monkeypatch.setenv("OCCJAX_EXPORT_CACHE", "")
    f = exported_jit(_f, static_argnames=("config",), name="test._f_off")
    before = compiled.STATS["fallback"]
    f(np.ones(2), np.ones(2), config=_Cfg())
    assert compiled.STATS["fallback"] == before + 1


# The warm start: two fresh processes run the same exported program. Every XLA compilation goes to
# the persistent cache (min compile time 0), so the second process must hit it for every program
# and must not trace the exported function; counted with jax.monitoring events. The default suite
# uses a small Newton loop (while_loop + LAPACK solve, the structure of the solvers, seconds to
# compile); the slow variant runs the joint solver through locate.solve_frames (the path of
# `occjax fit` and `occjax locate`; 1.5-3 min on a loaded 2-core machine).
_MONITOR = r"""
import json, sys
import jax
counts = {"compiles": 0, "hits": 0, "traced": []}
def duration(event, secs, **kw):
    if event == "/jax/core/compile/backend_compile_duration":
        counts["compiles"] += 1
    if event == "/jax/core/compile/jaxpr_trace_duration":
        counts["traced"].append(kw.get("fun_name", "?"))
def event(name, **kw):
    if name == "/jax/compilation_cache/cache_hits":
        counts["hits"] += 1
jax.monitoring.register_event_duration_secs_listener(duration)
jax.monitoring.register_event_listener(event)
import numpy as np
import occjax
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
from occjax import compiled
"""

_CHILD_NEWTON = (
    _MONITOR
    + r"""
import jax.numpy as jnp
from occjax.compiled import exported_jit

@exported_jit(static_argnames=("steps",), name="test.newton_solve")
def newton_solve(A, b, steps):  # x minimising |A x - b|^2 + |x|^4 / 4 by damped Newton steps
    def body(_, x):
        g = A.T @ (A @ x - b) + (x @ x) * x
        H = A.T @ A + (x @ x) * jnp.eye(x.size) + 2 * jnp.outer(x, x)
        return x - jnp.linalg.solve(H, g)
    return jax.lax.fori_loop(0, steps, body, jnp.zeros(A.shape[1]))

rng = np.random.default_rng(0)
A, b = rng.normal(size=(8, 3)), rng.normal(size=8)
x = newton_solve(A, b, steps=20)
counts["stats"] = dict(compiled.STATS)
counts["x"] = np.asarray(x).tolist()
print(json.dumps(counts))
"""
)

_CHILD_SOLVER = (
    _MONITOR
    + r"""
from occjax.locate import CameraSetup, solve_frames
rng = np.random.default_rng(0)
leds = np.array([[-0.5, -0.35, 3.0], [0.5, -0.35, 3.0], [-0.5, 0.35, 3.0], [0.5, 0.35, 3.0]])
C = np.array([0.05, -0.03, 1.0])
uv = 650 * (leds[:, :2] - C[:2]) / (leds[:, 2:] - C[2]) + [399.5, 299.5]
F = 10
pts = uv[None] + rng.normal(0, 0.3, (F, 4, 2))
world = np.broadcast_to(leds, (F, 4, 3)).copy()
out = solve_frames(pts, world, np.ones((F, 4), bool), CameraSetup(650.0, 399.5, 299.5, "test"),
                   np.zeros((F, 2)), np.full(F, 0.01))
counts["stats"] = dict(compiled.STATS)
counts["position"] = out["position"].tolist()
counts["status"] = list(out["status"])
print(json.dumps(counts))
"""
)


_CHILD_RECORDING = (
    _MONITOR
    + r"""
from occjax.decode import decode_recording
from occjax.io import read_recording
from occjax.locate import locate_recording
rec = read_recording(sys.argv[1])
dec = decode_recording(rec)
counts.update(compiles=0, hits=0, traced=[])  # the locate call only
res = json.loads(locate_recording(rec, decoded=dec).to_json())
counts["stats"] = dict(compiled.STATS)
counts["frames"] = res["frames"]
print(json.dumps(counts))
"""
)


def _two_processes(tmp_path, script, *args):
    env = {
        **os.environ,
        "OCCJAX_JAX_CACHE": str(tmp_path / "xla"),
        "OCCJAX_EXPORT_CACHE": str(tmp_path / "export"),
        "PYTHONPATH": os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
    }

    def child():
        r = subprocess.run([sys.executable, "-c", script, *args], capture_output=True, text=True, env=env, timeout=900)
        assert r.returncode == 0, r.stderr[-3000:]
        return json.loads(r.stdout.strip().splitlines()[-1])

    first, second = child(), child()
    assert first["stats"]["exported"] >= 1 and first["compiles"] > first["hits"]
    assert second["stats"]["exported"] == 0 and second["stats"]["loaded"] == first["stats"]["exported"]
    assert second["compiles"] == second["hits"], second  # every program came from the cache
    return first, second


def test_second_process_compiles_and_traces_nothing(tmp_path):
    first, second = _two_processes(tmp_path, _CHILD_NEWTON)
    assert "export_test.newton_solve" in first["traced"], first["traced"]  # the first process traced it ...
    assert "export_test.newton_solve" not in second["traced"], second["traced"]  # ... the second did not
    assert second["x"] == first["x"]
    rng = np.random.default_rng(0)
    A, b = rng.normal(size=(8, 3)), rng.normal(size=8)
    x = np.array(second["x"])
    np.testing.assert_allclose(A.T @ (A @ x - b) + (x @ x) * x, 0.0, atol=1e-9)  # the minimiser's gradient


@pytest.mark.slow
def test_second_process_solves_without_tracing_the_solver(tmp_path):
    first, second = _two_processes(tmp_path, _CHILD_SOLVER)
    assert "export_geometry.solve_batch" in first["traced"], first["traced"]
    assert not [t for t in second["traced"] if t.startswith("export_")], second["traced"]
    assert second["position"] == first["position"] and second["status"] == first["status"] == ["ok"] * 10


def test_second_process_locates_a_recording_without_tracing(tmp_path, default_rec):
    """The recording-level model (locate's default): its LM, statistics and model points are
    exported too, so a second process's locate traces no occjax program."""
    first, second = _two_processes(tmp_path, _CHILD_RECORDING, str(default_rec))
    for name in ("levenberg_marquardt", "statistics", "model_points"):
        assert f"export_geometry.recording.{name}" in first["traced"], first["traced"]
    assert not [t for t in second["traced"] if t.startswith("export_")], second["traced"]
    # and nothing runs op by op outside the programs (each eager jax.numpy op is its own small
    # compile: the motion models' comparison evaluated the residuals eagerly, 166 compiles and
    # ~6 s of a warm `occjax demo`; now one per loaded program)
    assert second["compiles"] <= second["stats"]["loaded"] + 5, (second["compiles"], second["stats"], second["traced"])
    assert second["frames"] == first["frames"]


@pytest.mark.slow
def test_solver_gives_the_same_bits_under_the_compiler_options():
    """The joint solver (optimistix LM under vmap) compiled with compiled.COMPILER_OPTIONS and with
    XLA's defaults: every output identical."""
    from occjax.geometry.solve import _solve_one, problem

    rng = np.random.default_rng(3)
    leds = np.array([[-0.5, -0.35, 3.0], [0.5, -0.35, 3.0], [-0.5, 0.35, 3.0], [0.5, 0.35, 3.0]])
    C = np.array([0.05, -0.03, 1.0])
    uv = 650 * (leds[:, :2] - C[:2]) / (leds[:, 2:] - C[2]) + [399.5, 299.5]
    pts = uv[None] + rng.normal(0, 0.3, (8, 4, 2))
    obs, cam, js = problem(
        pts, leds, np.ones((8, 4), bool), focal_prior=(650.0, 65.0), pixel_sigma=0.3, cx=399.5, cy=299.5
    )
    batch = lambda o, c: jax.vmap(lambda o, c: _solve_one(o, c, js))(o, c)
    got, ref = compiled.jit(batch)(obs, cam), jax.jit(batch)(obs, cam)
    assert np.all(np.asarray(ref.status) == 0)
    for a, b in zip(jax.tree_util.tree_leaves(got), jax.tree_util.tree_leaves(ref), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_problem_from_concrete_arrays_runs_no_jax_program():
    """geometry.problem (the solver's inputs, on every solve of `fit` and `locate`) on NumPy inputs
    builds NumPy leaves: no eager JAX op, each of which traces and compiles a small program in
    every new process. Under jit (traced inputs) the same function gives the same numbers."""
    from occjax.geometry.solve import problem

    rng = np.random.default_rng(1)
    F, N = 7, 5  # shapes no other test uses (eager ops are cached per shape within a process)
    pts, world = rng.normal(300, 100, (F, N, 2)), rng.normal(size=(N, 3))
    mask = rng.random((F, N)) > 0.2
    pts[0, 0] = np.nan  # masked by the non-finite centre
    kw = dict(imu_rp=rng.normal(0, 0.05, (F, 2)), focal_prior=(600.0, 30.0), pixel_sigma=np.full(F, 0.5), cx=400.0)
    with jax_events(TRACE, COMPILE) as events:
        obs, cam, js = problem(pts, world, mask, **kw)
    assert events == []
    leaves = jax.tree_util.tree_leaves((obs, cam))
    assert leaves and all(isinstance(x, np.ndarray) for x in leaves)
    assert not obs.mask[0, 0] and js.estimate_focal
    traced = jax.jit(lambda p: problem(p, world, mask, **kw)[:2])(pts)
    assert jax.tree_util.tree_structure(traced) == jax.tree_util.tree_structure((obs, cam))
    for a, b in zip(jax.tree_util.tree_leaves(traced), leaves, strict=True):
        np.testing.assert_array_equal(np.asarray(a), b)


def test_fast_compile_options_are_stored_and_used_when_reloaded(export_dir, monkeypatch):
    """exported_jit(fast_compile=True): the stored program carries compiled.FAST_COMPILE, and the
    program read back (a new process, or its prefetch) is compiled with it; the numbers equal
    the default options' within rounding."""
    seen = []
    jit = compiled.jit

    def spy(fn=None, **kw):
        seen.append(kw.get("compiler_options"))
        return jit(fn, **kw)

    f = exported_jit(_f, static_argnames=("config",), name="test._f_fast", fast_compile=True)
    x, w = np.linspace(0, 1, 5), np.ones(3)
    got = f(x, w, config=_Cfg(3.0))
    (path,) = export_dir.glob("test._f_fast-*.jaxexport")
    assert compiled._read(path)[2] == compiled.FAST_COMPILE
    monkeypatch.setattr(compiled, "jit", spy)
    compiled._MEMORY.clear()  # as in a new process: the program comes from the file
    again = f(x, w, config=_Cfg(3.0))
    compiled._load_compiled(path)  # the prefetch thread's load
    assert seen == [compiled.FAST_COMPILE] * 2
    ref = jax.jit(_f, static_argnames=("config",))(x, w, config=_Cfg(3.0))
    for a, b, c in zip(*(jax.tree_util.tree_leaves(o) for o in (got, again, ref)), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
        np.testing.assert_allclose(np.asarray(a), np.asarray(c), rtol=1e-14)


def test_model_check_under_fast_compile_equals_the_default_options(monkeypatch):
    """The model check (check_batch, exported with compiled.FAST_COMPILE: LLVM without its
    optimisation passes compiles it in ~0.3x the CPU time) gives the checks the default options
    give: every decision identical, every statistic within 1e-9 relative."""
    from occjax.geometry import check
    from occjax.geometry.camera import pinhole, project
    from occjax.geometry.rotation import pose_from_attitude

    rng = np.random.default_rng(5)
    n = 8
    leds = np.stack([rng.uniform(-1, 1, (n, 4)), rng.uniform(-1, 1, (n, 4)), np.full((n, 4), 3.0)], -1)
    C = np.stack([rng.uniform(-0.3, 0.3, n), rng.uniform(-0.3, 0.3, n), rng.uniform(0.8, 1.5, n)], -1)
    roll, pitch, yaw = (rng.uniform(-a, a, n) for a in (0.3, 0.3, 3.0))
    rv, tv = pose_from_attitude(C, roll, pitch, yaw)
    uv = np.asarray(jax.vmap(lambda L, r, t: project(L, r, t, pinhole(650.0, 399.5, 299.5)))(leds, rv, tv))
    uv = uv + rng.normal(0, 0.3, uv.shape)
    uv[3, 1] += 4.0  # a fault: one LED 13 sigma off
    imu = np.stack([roll, pitch], -1) + rng.normal(0, 0.01, (n, 2))
    obs = check.observations(uv, leds, np.ones((n, 4), bool), 0.3, imu, np.full(n, 0.01))
    args = (C, np.asarray(rv), np.full(n, 650.0), np.full(n, 399.5), np.full(n, 299.5))
    fast, _ = check.check_solutions(*args, obs)
    default = compiled.jit(check.check_batch.__wrapped__, static_argnames=("estimate_focal", "estimate_pp", "alpha"))
    monkeypatch.setattr(check, "check_batch", default)
    ref, _ = check.check_solutions(*args, obs)
    assert not fast.passed[3] and fast.passed.sum() >= n - 2
    for a, b in zip(jax.tree_util.tree_leaves(fast), jax.tree_util.tree_leaves(ref), strict=True):
        a, b = np.asarray(a), np.asarray(b)
        if a.dtype.kind in "biu":
            np.testing.assert_array_equal(a, b)
        else:
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12)


def test_precompile_makes_the_program_before_its_call(export_dir):
    """compiled.precompile: the program of a later call is traced, exported and compiled in a
    background thread; the call takes it (no compilation of its own) and gives the plain jit's
    numbers; a second precompile of the same shapes, or one under a transformation, starts nothing."""
    f = exported_jit(_f, static_argnames=("config",), name="test._f_pre")
    x, w = np.linspace(0, 1, 5), np.ones(3)
    before = dict(compiled.STATS)
    assert compiled.precompile(f, np.zeros(5), np.zeros(3), config=_Cfg(3.0))  # values unused
    assert not compiled.precompile(f, x, w, config=_Cfg(3.0))  # the same program: already under way
    for t in list(compiled._PRECOMPILING):
        t.join()
    with jax_events() as compiles:
        got = f(x, w, config=_Cfg(3.0))
    assert compiles == []
    assert compiled.STATS["precompiled"] == before["precompiled"] + 1
    assert compiled.STATS["exported"] == before["exported"] + 1  # exported once, by the thread
    ref = jax.jit(_f, static_argnames=("config",))(x, w, config=_Cfg(3.0))
    for a, b in zip(jax.tree_util.tree_leaves(got), jax.tree_util.tree_leaves(ref), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    calls = []
    jax.jit(lambda x: calls.append(compiled.precompile(f, x, w, config=_Cfg(3.0))) or x)(x)
    assert calls == [False]


def test_recording_model_precompiles_its_lm_and_solution_points(export_dir, monkeypatch):
    """solve_recording starts its LM and solution points compiling (compiled.precompile) while its
    first statistics compile: both calls then take the precompiled programs (the shapes the
    thread was given match the calls'), and the solution equals one made without the thread."""
    from occjax.geometry.camera import pinhole, project
    from occjax.geometry.recording import solve_recording
    from occjax.geometry.rotation import pose_from_attitude, so3_exp

    rng = np.random.default_rng(7)
    n = 6
    leds = np.broadcast_to(
        np.array([[-0.5, -0.35, 3.0], [0.5, -0.35, 3.0], [-0.5, 0.35, 3.0], [0.4, 0.3, 3.0]]), (n, 4, 3)
    )
    C = np.stack([np.linspace(-0.2, 0.2, n), np.zeros(n), np.full(n, 1.2)], -1)
    rv, tv = pose_from_attitude(C, rng.normal(0, 0.05, n), rng.normal(0, 0.05, n), rng.normal(0, 0.3, n))
    uv = np.asarray(jax.vmap(lambda L, r, t: project(L, r, t, pinhole(650.0, 399.5, 299.5)))(leds, rv, tv))
    uv = uv + rng.normal(0, 0.2, uv.shape)
    args = (uv, np.broadcast_to(0.04 * np.eye(2), (n, 4, 2, 2)), leds, np.ones((n, 4), bool))
    kw = dict(
        R0=np.asarray(so3_exp(jnp.asarray(rv))),
        C0=C + 0.01,
        t_s=np.arange(n) / 30.0,
        focal_px=650.0,
        cx=399.5,
        cy=299.5,
    )
    before = compiled.STATS["precompiled"]
    got = solve_recording(*args, **kw)
    assert compiled.STATS["precompiled"] == before + 2
    compiled._MEMORY.clear()
    monkeypatch.setenv("OCCJAX_PRECOMPILE", "0")
    ref = solve_recording(*args, **kw)
    assert compiled.STATS["precompiled"] == before + 2
    np.testing.assert_array_equal(np.asarray(got.position_m), np.asarray(ref.position_m))
    assert np.all(np.isfinite(np.asarray(got.position_m)))

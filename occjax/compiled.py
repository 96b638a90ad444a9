"""Compiled programs kept across processes: ``exported_jit``, a ``jax.jit`` whose traced program is
stored on disk (``jax.export``) per static arguments and input shapes.

A fresh process normally re-traces every jitted function before the persistent XLA cache can
serve its compiled code; for the joint solver (optimistix LM under ``vmap``) the tracing alone
takes 3-8 s. ``exported_jit(fn)`` looks the program up in ``$OCCJAX_EXPORT_CACHE`` (default
``~/.cache/occjax/export``; empty disables it) instead: a hit deserialises the StableHLO (no
tracing) and the persistent compilation cache (``occjax.jax_settings()``) supplies the
executable, so the first call of a warm process costs about a second instead of the trace.

A stored program is keyed by the function, its static arguments, the shapes and dtypes of its
inputs, the versions of jax/jaxlib, the x64 flag and a fingerprint of occjax's source files, so
an edit to occjax, an upgrade or another setting makes a new program (older ones of the same
function are deleted when a new one is written). Calls under a JAX transformation (``grad``,
``vmap``, an outer ``jit``) and calls with non-array inputs use the plain ``jax.jit``.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import importlib
import inspect
import json
import os
import re
import tempfile
import threading
from concurrent.futures import Future
from pathlib import Path

import jax
import numpy as np

from occjax import shipped

_MEMORY: dict = {}  # key -> (callable on flat leaves, output recipe)

COMPILER_OPTIONS = {"xla_cpu_use_fusion_emitters": False}
"""XLA options of occjax's compiled programs: XLA:CPU's LLVM-IR fusion emitters instead of the
MLIR ones (default in jaxlib 0.10) compile the joint solver in 0.65x the CPU time with bit-identical
outputs (docs/performance.md); a GPU backend ignores ``xla_cpu_*`` options."""


FAST_COMPILE = {"xla_backend_optimization_level": 0}
"""Extra XLA options of programs that run a few times per recording, so that their compilation, not
their run, is what a user waits for (``exported_jit(..., fast_compile=True)``: the model check,
the recording model's solution points): LLVM without its optimisation passes compiles them in
~0.3x the CPU time, runs them ~1.5x slower (ms per recording) and moves their outputs by rounding
only (docs/performance.md, round 6). Not for the solvers: their iterations run ~3x slower, and the
per-frame LM, which stops at a 1e-8 tolerance, ends elsewhere within it (3e-8 m)."""


def jit(fn=None, *, compiler_options: dict | None = None, **kw):
    """``jax.jit`` with :data:`COMPILER_OPTIONS` (usable as ``@jit`` or ``@jit(static_argnames=...)``),
    updated by ``compiler_options``.

    JAX takes compiler options only on a top-level jit: a call with traced inputs (inside another
    ``jit``, ``vmap`` or ``grad``) runs the same function through a plain ``jax.jit``."""
    if fn is None:
        return functools.partial(jit, compiler_options=compiler_options, **kw)
    top = jax.jit(fn, compiler_options={**COMPILER_OPTIONS, **(compiler_options or {})}, **kw)
    plain = jax.jit(fn, **kw)

    @functools.wraps(fn)
    def call(*args, **kwargs):
        traced = any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves((args, kwargs)))
        return (plain if traced else top)(*args, **kwargs)

    call.jitted, call.lower = top, top.lower
    return call


STATS = {"exported": 0, "loaded": 0, "fallback": 0, "prefetched": 0, "precompiled": 0}  # counters (tests, benchmarks)
_LOCK = threading.Lock()  # guards _MEMORY (compiled.precompile's thread fills it)


def cache_dir() -> Path | None:
    d = os.environ.get("OCCJAX_EXPORT_CACHE", os.path.join(os.path.expanduser("~"), ".cache", "occjax", "export"))
    return Path(d) if d else None


@functools.cache
def source_fingerprint() -> str:
    """sha1 over occjax's .py files (path and content): any edit makes new programs."""
    root = Path(__file__).resolve().parent
    h = hashlib.sha1()
    for p in sorted(root.rglob("*.py")):
        h.update(str(p.relative_to(root)).encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def exported_jit(
    fn=None, *, static_argnames: tuple[str, ...] = (), name: str | None = None, fast_compile: bool = False
):
    """Decorator: ``jax.jit(fn, static_argnames=...)`` with its traced programs stored on disk.

    Static fields of outputs (equinox ``field(static=True)``) may be numbers, strings or None.
    Static arguments (by position or keyword) must be hashable with a ``repr`` that identifies them
    (NamedTuples, numbers, strings, equinox modules); one whose repr shows a lambda or an address
    uses the plain ``jax.jit``. Outputs may be arrays, tuples, lists, dicts, NamedTuples or dataclasses
    (e.g. ``equinox.Module``) of arrays. ``fast_compile``: compile with :data:`FAST_COMPILE` too.
    """
    if fn is None:
        return functools.partial(exported_jit, static_argnames=static_argnames, name=name, fast_compile=fast_compile)
    options = dict(FAST_COMPILE) if fast_compile else {}
    jitted = jit(fn, static_argnames=static_argnames, compiler_options=options)
    plain = jax.jit(fn, static_argnames=static_argnames)  # for tracing inside the exported program
    label = name or f"{fn.__module__}.{fn.__qualname__}"
    signature = inspect.signature(fn)

    def prepare(args, kwargs):
        """(memory key, file key, host leaves, treedef, static arguments), or None where the plain
        jit runs (no export cache, an unstable static argument, traced inputs)."""
        bound = signature.bind(*args, **kwargs)
        bound.apply_defaults()
        dynamic = dict(bound.arguments)
        static = {k: dynamic.pop(k) for k in static_argnames}
        leaves, treedef = jax.tree_util.tree_flatten(dynamic)
        static_text = repr(sorted(static.items()))
        if cache_dir() is None or _UNSTABLE.search(static_text) or not all(_concrete(x) for x in leaves):
            return None
        leaves = _uniform_leaves(leaves)
        sig = tuple((np.shape(x), str(x.dtype)) for x in leaves)
        key = (label, static_text, str(treedef), sig, repr(sorted(options.items())))
        memory_key = (key, tuple(sorted(static.items())))  # in a process: the static values themselves
        return memory_key, key, leaves, treedef, static

    def load(key, leaves, treedef, static):
        return _load_or_export(key, plain, treedef, leaves, static, options)

    @functools.wraps(fn)
    def call(*args, **kwargs):
        prep = prepare(args, kwargs)
        if prep is None:
            STATS["fallback"] += 1
            return jitted(*args, **kwargs)
        memory_key, key, leaves, treedef, static = prep
        with _LOCK:
            prog = _MEMORY.get(memory_key)
        if isinstance(prog, Future):  # being made by compiled.precompile's thread: wait for it
            try:
                prog = prog.result()
                STATS["precompiled"] += 1
            except Exception:  # (made here instead)
                prog = None
            with _LOCK:
                _MEMORY[memory_key] = prog
        if prog is None:
            prog = load(key, leaves, treedef, static)
            with _LOCK:
                _MEMORY[memory_key] = prog
        run, recipe = prog
        return _rebuild(recipe, iter(run(*leaves)))

    call.prepare, call.load = prepare, load
    call.jitted = jitted
    return call


def _uniform_leaves(leaves) -> list:
    """The inputs of an exported program in one placement, whatever the caller passes.

    A ``jax.Array`` (an earlier program's output) is committed to its device and NumPy input is
    not; ``jit`` lowers the program once for each mix (the committed arguments get sharding
    annotations), and each lowering is another XLA compilation and another persistent-cache entry
    of the same program. The recording model calls its solver and statistics first with NumPy
    inputs, then with its own outputs: 4 compilations instead of 2 in a cold ``occjax demo``
    (8-10 s each at load ~3), 2 more executables to load in a warm one. On the CPU every input is
    given as a host array (no copy for NumPy; a CPU ``jax.Array`` converts without a transfer);
    on an accelerator every input is committed to the default device."""
    if jax.default_backend() == "cpu":
        return [np.asarray(x) for x in leaves]
    device = jax.devices()[0]
    return [x if isinstance(x, jax.Array) and x.committed else jax.device_put(x, device) for x in leaves]


_LAPACK_CHECKS = [
    jax.export.DisabledSafetyCheck.custom_call(f"lapack_{t}{op}_ffi")
    for t in "sdcz"
    for op in ("geqrf", "orgqr", "ungqr", "ormqr", "unmqr", "potrf", "getrf", "gesdd", "gesvd", "syevd", "heevd")
    + ("trsm", "gees", "geev", "gehrd", "sytrd", "hetrd", "geqp3", "gtsv")
]


# a static argument whose repr does not identify it across processes (a lambda, an object address)
_UNSTABLE = re.compile(r"<lambda>|<locals>| at 0x[0-9a-f]+")


def _concrete(x) -> bool:
    if isinstance(x, jax.core.Tracer):
        return False
    return isinstance(x, jax.Array | np.ndarray | np.generic | bool | int | float)


def _digest(key) -> str:
    return _digest_repr(repr(key))


def _digest_repr(key_repr: str) -> str:
    extra = (jax.__version__, jax.lib.__version__, bool(jax.config.jax_enable_x64), jax.default_backend())
    return hashlib.sha1(repr((key_repr, extra, source_fingerprint())).encode()).hexdigest()[:20]


def _local_path(folder: Path, label: str, key_repr: str) -> Path:
    """Where the export cache keeps the program of a key (``repr(key)``) for this occjax source."""
    return folder / f"{_file_name(label)}-{source_fingerprint()[:10]}-{_digest_repr(key_repr)}.jaxexport"


def _file_name(label: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]", "_", label)


def _read(path: Path):
    """(exported program, output recipe, compiler options) of a stored program: two JSON header
    lines, then the serialised export."""
    recipe_text, options_text, blob = path.read_bytes().split(b"\n", 2)
    exp = jax.export.deserialize(bytearray(blob))
    return exp, _parse_recipe(recipe_text.decode()), json.loads(options_text)


def _load_or_export(key, jitted, treedef, leaves, static, options):
    label = key[0]
    folder = cache_dir()
    stem = f"{_file_name(label)}-{source_fingerprint()[:10]}"
    path = _local_path(folder, label, repr(key))
    pending = _PREFETCH.pop(path.name, None)
    if pending is not None and pending.cancel():  # not started yet: load it here, beside the thread
        pending = None
    if pending is not None:
        try:
            prog = pending.result()
            STATS["prefetched"] += 1
            return prog
        except Exception:  # (the file went away or is unreadable: the usual path below)
            pass
    from_shipped = False
    if not path.is_file():  # a program shipped with occjax (occjax.shipped) for these shapes?
        entry = shipped.find(key)
        from_shipped = entry is not None and shipped.install(entry, path)
    if path.is_file():
        try:
            exp, recipe, stored = _read(path)
            if from_shipped and os.environ.get("OCCJAX_SHIPPED_VERIFY") == "1":
                fresh, fresh_recipe = _export(label, jitted, treedef, leaves, static)
                same = module_text(fresh) == module_text(exp) and _format_recipe(fresh_recipe) == _format_recipe(recipe)
                if not same or stored != options:
                    shipped.STATS["mismatch"] += 1
                    raise ValueError(f"shipped program {path.name} differs from its trace")
                shipped.STATS["verified"] += 1
            STATS["loaded"] += 1
            _touch(path)
            return jit(exp.call, compiler_options=stored), recipe
        except Exception:  # unreadable or from an incompatible jax: make it again
            path.unlink(missing_ok=True)

    exp, recipe = _export(label, jitted, treedef, leaves, static)
    STATS["exported"] += 1
    try:
        folder.mkdir(parents=True, exist_ok=True)
        for old in folder.glob(f"{_file_name(label)}-*.jaxexport"):
            if not old.name.startswith(stem):  # made by other occjax sources: never used again
                old.unlink(missing_ok=True)
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=".tmp-")
        with os.fdopen(fd, "wb") as f:
            f.write(_format_recipe(recipe).encode() + b"\n" + json.dumps(options).encode() + b"\n")
            f.write(bytes(exp.serialize()))
        os.replace(tmp, path)
    except OSError:  # a read-only or full disk: keep going without storing
        pass
    return jit(exp.call, compiler_options=options), recipe


def module_text(exp) -> str:
    """An exported program's StableHLO without its debug information (locations name the source
    files' paths and lines), as JAX's persistent-cache key sees it."""
    from jax._src.interpreters import mlir
    from jax._src.lib.mlir import ir, passmanager

    with mlir.make_ir_context():
        module = ir.Module.parse(exp.mlir_module_serialized)
        passmanager.PassManager.parse("builtin.module(strip-debuginfo)").run(module.operation)
        return str(module)


def _export(label, jitted, treedef, leaves, static):
    """Trace and export ``jitted`` on the shapes of ``leaves``: (``jax.export.Exported``, output recipe)."""
    captured = {}

    def flat(*xs):  # flat leaves in, flat leaves out; the output structure is noted while tracing
        out = jitted(**jax.tree_util.tree_unflatten(treedef, xs), **static)
        captured["recipe"] = _recipe(out)
        return tuple(jax.tree_util.tree_leaves(out))

    flat.__name__ = flat.__qualname__ = f"export_{_file_name(label)}"  # the name jax's trace events report
    specs = [jax.ShapeDtypeStruct(np.shape(x), x.dtype) for x in leaves]
    flat_jit = jax.jit(flat)  # only lowered, never compiled
    # a local cache tied to this jax version: LAPACK custom calls need no cross-version guarantee
    try:
        exp = jax.export.export(flat_jit, disabled_checks=_LAPACK_CHECKS)(*specs)
    except ValueError:  # another custom call: find every target in the lowered module (one more lowering)
        text = flat_jit.lower(*specs).as_text()
        targets = sorted(set(re.findall(r"custom_call @([A-Za-z0-9_]+)", text)))
        checks = [jax.export.DisabledSafetyCheck.custom_call(t) for t in targets]
        exp = jax.export.export(flat_jit, disabled_checks=checks)(*specs)
    return exp, captured["recipe"]


# -- precompile: a program a process is about to need, made in a background thread ---------------
_PRECOMPILING: list = []  # threads of precompile (joined at exit: XLA must not be compiling then)


def precompile(fn, *args, **kwargs) -> bool:
    """Start making, in a background thread, the program that ``fn(*args, **kwargs)`` (an
    :func:`exported_jit` function) will run: read or traced and exported, then compiled (the
    executable from the persistent cache when it is there). A later call with inputs of the same
    shapes waits for it instead of making it again. Returns whether a thread was started (not on
    an accelerator, under a transformation, without an export cache, with ``OCCJAX_PRECOMPILE=0``,
    or when the program is already made or being made).

    A cold process spends most of its first solve compiling its solvers one after the other; XLA
    releases the GIL while it compiles, so a program whose inputs' shapes are known before the
    current one has run (the recording model's LM while its first statistics compile) compiles
    on another core at the same time. The arguments' values are not used."""
    if os.environ.get("OCCJAX_PRECOMPILE", "1") == "0" or jax.default_backend() != "cpu":
        return False
    prep = fn.prepare(args, kwargs)
    if prep is None:
        return False
    memory_key, key, leaves, treedef, static = prep
    with _LOCK:
        if memory_key in _MEMORY:
            return False
        fut = _MEMORY[memory_key] = Future()
    fut.set_running_or_notify_cancel()
    specs = [jax.ShapeDtypeStruct(np.shape(x), x.dtype) for x in leaves]

    def work():
        try:
            run, recipe = fn.load(key, leaves, treedef, static)
            fut.set_result((run.lower(*specs).compile(), recipe))
        except BaseException as e:  # (the call makes it itself)
            fut.set_exception(e)

    thread = threading.Thread(target=work, name="occjax-precompile", daemon=True)
    if not _PRECOMPILING:
        import atexit

        atexit.register(lambda: [t.join() for t in list(_PRECOMPILING)])
    _PRECOMPILING.append(thread)
    thread.start()
    return True


# -- prefetch: the stored programs a process will likely call, loaded in a background thread -----
_PREFETCH: dict = {}  # file name -> Future of (callable on flat leaves, output recipe)
PREFETCH_LIMIT = 8


def _touch(path: Path) -> None:
    """Mark a stored program as used now (its mtime orders :func:`prefetch`)."""
    try:
        os.utime(path)
    except OSError:
        pass


def _load_compiled(path: Path):
    """A stored program compiled for its own input shapes (the executable from the persistent
    cache when it is there): (``jax.stages.Compiled``, output recipe)."""
    exp, recipe, options = _read(path)
    specs = [jax.ShapeDtypeStruct(a.shape, a.dtype) for a in exp.in_avals]
    prog = jit(exp.call, compiler_options=options).lower(*specs).compile()
    _touch(path)
    return prog, recipe


def prefetch(limit: int | None = None) -> int:
    """Start loading, in one background thread, the ``limit`` (default :data:`PREFETCH_LIMIT`)
    most recently used stored programs of this occjax source; returns how many.

    A warm process spends most of its first solve reading the executables of its programs from
    the persistent cache (1.6 s of CPU for the 6 programs of ``occjax locate`` on the default
    recording: proportional to their size, not to the work) before it can run them. Called at
    the start of a command, that happens while the frames are read and decoded, on the other core
    (XLA releases the GIL). A call whose program is being loaded waits for it; one whose program
    has not been reached yet loads it itself (beside the thread); one never called costs its load,
    and at exit only the load under way is finished. CPU backend only (on an
    accelerator inputs are committed device arrays, which the compiled program was not lowered
    for), and not with ``OCCJAX_PREFETCH=0`` or without an export cache."""
    folder = cache_dir()
    if folder is None or os.environ.get("OCCJAX_PREFETCH", "1") == "0" or jax.default_backend() != "cpu":
        return 0
    limit = PREFETCH_LIMIT if limit is None else limit
    for entry in shipped.entries():  # a fresh clone: the programs shipped with occjax (occjax.shipped)
        path = _local_path(folder, entry["label"], entry["key"])
        if not path.is_file():
            shipped.install(entry, path)
    try:
        paths = [p for p in folder.glob(f"*-{source_fingerprint()[:10]}-*.jaxexport") if p.name not in _PREFETCH]
        paths.sort(key=lambda p: p.stat().st_mtime, reverse=True)
    except OSError:
        return 0
    paths = paths[:limit]
    if not paths:
        return 0
    import atexit
    import threading
    from concurrent.futures import Future

    jobs = [(p, Future()) for p in paths]
    for p, fut in jobs:
        _PREFETCH[p.name] = fut
    stop = threading.Event()

    def work():
        for p, fut in jobs:
            if stop.is_set() or not fut.set_running_or_notify_cancel():
                fut.cancel()
                continue
            try:
                fut.set_result(_load_compiled(p))
            except BaseException as e:  # (the caller loads it itself)
                fut.set_exception(e)

    thread = threading.Thread(target=work, name="occjax-prefetch", daemon=True)

    def finish():  # at exit: the load under way completes, the others are dropped
        stop.set()
        thread.join()

    atexit.register(finish)
    thread.start()
    return len(paths)


# -- output structure: a small recipe (JSON-like) instead of a pickled treedef -------------------
def _recipe(tree):
    if isinstance(tree, jax.Array | jax.ShapeDtypeStruct | np.ndarray):
        return "leaf"
    if isinstance(tree, tuple) and hasattr(tree, "_fields"):
        return ("namedtuple", _qualname(type(tree)), [_recipe(v) for v in tree])
    if isinstance(tree, tuple | list):
        return (type(tree).__name__, [_recipe(v) for v in tree])
    if isinstance(tree, dict):
        return ("dict", [(k, _recipe(tree[k])) for k in sorted(tree)])
    if dataclasses.is_dataclass(tree):
        fields = [
            (
                f.name,
                _static_value(getattr(tree, f.name)) if f.metadata.get("static") else _recipe(getattr(tree, f.name)),
            )
            for f in dataclasses.fields(tree)
        ]
        return ("dataclass", _qualname(type(tree)), fields)
    if tree is None:
        return "none"
    raise TypeError(f"exported_jit: unsupported output type {type(tree).__name__}")


def _static_value(v):
    """A static field of an output (equinox ``field(static=True)``: not a leaf) kept as its value."""
    if v is None or isinstance(v, bool | int | float | str):
        return ("const", v)
    raise TypeError(f"exported_jit: unsupported static output field {type(v).__name__}")


def _qualname(cls) -> str:
    return f"{cls.__module__}:{cls.__qualname__}"


def _resolve(name: str):
    module, qual = name.split(":")
    obj = importlib.import_module(module)
    for part in qual.split("."):
        obj = getattr(obj, part)
    return obj


def _rebuild(recipe, leaves):
    """The output pytree (in ``tree_leaves`` order: dicts sorted, dataclass fields in order)."""
    if recipe == "leaf":
        return next(leaves)
    if recipe == "none":
        return None
    kind = recipe[0]
    if kind == "const":
        return recipe[1]
    if kind == "namedtuple":
        return _resolve(recipe[1])(*[_rebuild(r, leaves) for r in recipe[2]])
    if kind in ("tuple", "list"):
        vals = [_rebuild(r, leaves) for r in recipe[1]]
        return tuple(vals) if kind == "tuple" else vals
    if kind == "dict":
        return {k: _rebuild(r, leaves) for k, r in recipe[1]}
    cls = _resolve(recipe[1])
    obj = object.__new__(cls)  # frozen dataclasses (equinox modules): set the fields directly
    for k, r in recipe[2]:
        object.__setattr__(obj, k, _rebuild(r, leaves))
    return obj


def _format_recipe(recipe) -> str:
    return json.dumps(recipe)


def _parse_recipe(text: str):
    """Inverse of :func:`_format_recipe` (JSON turned the tuples into lists)."""

    def fix(r):
        if isinstance(r, str):
            return r
        kind = r[0]
        if kind == "const":
            return (kind, r[1])
        if kind == "namedtuple":
            return (kind, r[1], [fix(v) for v in r[2]])
        if kind in ("tuple", "list"):
            return (kind, [fix(v) for v in r[1]])
        if kind == "dict":
            return (kind, [(k, fix(v)) for k, v in r[1]])
        return (kind, r[1], [(k, fix(v)) for k, v in r[2]])

    return fix(json.loads(text))

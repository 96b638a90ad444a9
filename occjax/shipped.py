"""Compiled programs shipped with occjax (``occjax/shipped/``), so that a fresh clone's first
``occjax demo`` / ``occjax locate`` loads its solvers instead of tracing and compiling them.

``scripts/build_shipped_programs.py`` runs ``occjax demo`` and ``occjax locate datasets/default``
with empty caches and stores what they made: the exported programs (``occjax.compiled``'s
``.jaxexport`` files: StableHLO + output recipe) under ``shipped/export/`` and their XLA:CPU
executables (JAX persistent-cache entries, ``<key>-cache``) under ``shipped/xla/``, with
``manifest.json``. When a process needs a program that is not in its own export cache,
:func:`find` looks it up here and :func:`install` copies it (and its executables) into the
user's caches, after which the usual load path runs (the JAX cache then hits).

Used only when everything that decides the compiled code matches the build exactly
(:func:`guard`); anything else and occjax traces and compiles as without it (same results):

- the versions of jax, jaxlib, equinox, optimistix, lineax, jaxtyping and numpy, the backend (CPU
  only), the x64 flag and ``XLA_FLAGS``;
- the host CPU: machine type and the CPU feature flags (``/proc/cpuinfo``; no shipped programs off
  Linux). JAX's cache key for a CPU executable holds the jaxlib version, platform name ("cpu") and
  compile options but not the CPU's features, while XLA:CPU compiles for the host's features; on
  loading an executable built for features this CPU lacks, XLA only logs "Target machine feature
  ... is not supported on the host machine ... could lead to execution errors such as SIGILL".
- per program: the sha1 of every occjax source file that the program's module imports,
  transitively (:func:`source_closure`), as at the build. An edit there makes that program
  stale: not used, and ``tests/test_shipped.py`` fails until the programs are rebuilt.

``OCCJAX_SHIPPED=0`` turns it off (the test suite does, but for its own tests).
"""

from __future__ import annotations

import ast
import functools
import hashlib
import json
import os
import platform
import shutil
import tempfile
from importlib import metadata
from pathlib import Path

ROOT = Path(__file__).resolve().parent  # the occjax package
SHIPPED = ROOT / "shipped"
DISTRIBUTIONS = ("jax", "jaxlib", "equinox", "optimistix", "lineax", "jaxtyping", "numpy")
STATS = {"installed": 0, "stale": 0, "verified": 0, "mismatch": 0}  # counters (tests, benchmarks)


def enabled() -> bool:
    return os.environ.get("OCCJAX_SHIPPED", "1") != "0"


@functools.cache
def host_cpu() -> str | None:
    """Machine type and the sorted CPU feature flags of this host (None where unknown: not Linux)."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return None
    flags = set()
    for line in text.splitlines():
        name, _, value = line.partition(":")
        if name.strip() in ("flags", "Features"):  # x86 / ARM
            flags |= set(value.split())
    if not flags:
        return None
    return f"{platform.machine()}:{' '.join(sorted(flags))}"


def guard() -> dict:
    """What the shipped programs' compiled code depends on besides occjax's sources (see the module
    docstring); equal to the manifest's ``guard`` or nothing shipped is used."""
    import jax

    versions = {}
    for name in DISTRIBUTIONS:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return {
        "versions": versions,
        "backend": jax.default_backend(),
        "x64": bool(jax.config.jax_enable_x64),
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "host_cpu": host_cpu(),
    }


@functools.cache
def manifest() -> dict | None:
    try:
        return json.loads((SHIPPED / "manifest.json").read_text())
    except (OSError, ValueError):
        return None


@functools.cache
def usable() -> bool:
    """Whether this process may use the shipped programs (on, present, the guard matches)."""
    m = manifest() if enabled() else None
    return m is not None and m.get("guard") == guard() and guard()["host_cpu"] is not None


def program_key(key_repr: str) -> str:
    """The shipped name of an exported program's key (``repr`` of ``occjax.compiled``'s key: label,
    static arguments, input structure, shapes and dtypes, compiler options; no source fingerprint)."""
    return hashlib.sha1(key_repr.encode()).hexdigest()[:20]


@functools.cache
def file_sha1(rel: str) -> str | None:
    try:
        return hashlib.sha1((ROOT.parent / rel).read_bytes()).hexdigest()
    except OSError:
        return None


def _module_file(module: str) -> Path | None:
    p = ROOT.parent.joinpath(*module.split("."))
    if (p / "__init__.py").is_file():
        return p / "__init__.py"
    return p.with_suffix(".py") if p.with_suffix(".py").is_file() else None


@functools.cache
def _imports(path: Path, module: str) -> frozenset[str]:
    """occjax modules imported anywhere in ``path`` (module ``module``), relative imports resolved."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")
                parts = parts[: len(parts) - node.level + 1]
                base = ".".join(parts + ([node.module] if node.module else []))
            out.add(base)
            out |= {f"{base}.{a.name}" for a in node.names}  # (a submodule, where it is one)
    # (not this module: it decides which programs are used, never what they compute)
    return frozenset(m for m in out if m.split(".")[0] == "occjax" and m != __name__ and _module_file(m) is not None)


def source_closure(module: str) -> list[str]:
    """The occjax source files (paths relative to the repository root) that ``module`` imports,
    transitively, with the packages' ``__init__.py`` files: every occjax file whose code can run
    while the module's functions are traced."""
    seen: dict[Path, None] = {}
    todo = [module]
    while todo:
        m = todo.pop()
        path = _module_file(m)
        if path is None or path in seen:
            continue
        seen[path] = None
        parts = m.split(".")
        todo += [".".join(parts[:i]) for i in range(1, len(parts))]
        todo += sorted(_imports(path, m))
    return sorted(str(p.relative_to(ROOT.parent)) for p in seen)


def fresh(entry: dict) -> bool:
    """Whether a manifest entry's program is current: every source file it depends on unchanged."""
    return all(file_sha1(rel) == sha for rel, sha in entry["deps"].items())


def find(key) -> dict | None:
    """The manifest entry of the program of ``key`` when it can be used here, else None."""
    if not usable():
        return None
    entry = manifest()["programs"].get(program_key(repr(key)))
    if entry is None:
        return None
    if not fresh(entry):
        STATS["stale"] += 1
        return None
    return entry


def _copy(src: Path, dst: Path) -> None:
    """Atomic copy (readers never see a partial file); an existing ``dst`` is kept."""
    if dst.exists():
        return
    dst.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=dst.parent, prefix=".tmp-")
    os.close(fd)
    shutil.copyfile(src, tmp)
    os.replace(tmp, dst)


def install(entry: dict, export_path: Path) -> bool:
    """Copy a shipped program to ``export_path`` (the user's export cache) and its executables into
    JAX's persistent cache (when one is set); returns whether the program was copied."""
    import jax

    try:
        cache = jax.config.jax_compilation_cache_dir
        if cache:
            for name in entry["xla"]:
                _copy(SHIPPED / "xla" / name, Path(cache) / name)
        _copy(SHIPPED / "export" / entry["export"], export_path)
    except OSError:  # a read-only or full disk: compile as usual
        return False
    STATS["installed"] += 1
    return True


def entries() -> list[dict]:
    """The usable, current manifest entries (for ``compiled.prefetch``)."""
    if not usable():
        return []
    return [e for e in manifest()["programs"].values() if fresh(e)]


def problems() -> list[str]:
    """Why the shipped programs are stale for this checkout's sources ([] when current): a source
    file a program depends on changed, its module's imports changed, or a file is missing."""
    m = manifest()
    if m is None:
        return ["no occjax/shipped/manifest.json"]
    out = []
    for entry in m["programs"].values():
        changed = [rel for rel, sha in entry["deps"].items() if file_sha1(rel) != sha]
        if changed:
            out.append(f"{entry['label']}: {', '.join(changed)} changed since the build")
        closure = source_closure(entry["module"])
        if closure != sorted(entry["deps"]):
            out.append(f"{entry['label']}: its module's imports changed: {sorted(set(closure) ^ set(entry['deps']))}")
        for path in [SHIPPED / "export" / entry["export"], *[SHIPPED / "xla" / x for x in entry["xla"]]]:
            if not path.is_file():
                out.append(f"{entry['label']}: {path.name} missing")
    return out

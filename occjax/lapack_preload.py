"""jaxlib's LAPACK kernels without importing all of ``scipy.linalg`` (0.7-0.9 s of a process's start).

jaxlib's CPU linear algebra (``lapack_*_ffi`` custom calls: Cholesky, LU, QR, eigh...) takes its
LAPACK routines from SciPy: the first such program of a process calls ``_lapack.initialize()``,
which imports ``scipy.linalg.cython_blas`` and ``scipy.linalg.cython_lapack``. Importing those the
normal way imports the ``scipy.linalg`` package first (its ``__init__`` pulls in most of SciPy's
linear algebra in Python): that import was 0.93 s of a warm ``occjax fit`` process's first solve
(docs/performance.md). The two modules themselves are Cython extension modules that depend on
nothing in ``scipy.linalg``; :func:`preload` loads them from their files under their own names
(tens of ms), so jaxlib's import finds them in ``sys.modules``.

If ``scipy.linalg`` is imported later (scipy.optimize, scipy.stats...), it runs as usual; a
one-shot import hook sets its ``cython_blas`` / ``cython_lapack`` attributes to the preloaded
modules (a package's submodule attribute is otherwise set only when the import system loads the
submodule itself). Anything unexpected (another SciPy layout, an import error) leaves the normal
import path in place.
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import importlib.util
import os
import sys

NAMES = ("cython_blas", "cython_lapack")
STATE = {"preloaded": False, "reason": ""}  # what preload() did (tests, benchmarks)


class _SetSubmodules(importlib.abc.MetaPathFinder):
    """On the import of ``scipy.linalg``: after its ``__init__`` ran, bind the preloaded modules
    as its attributes. Removes itself on first use."""

    def find_spec(self, fullname, path, target=None):
        if fullname != "scipy.linalg":
            return None
        if self in sys.meta_path:
            sys.meta_path.remove(self)
        spec = None
        for finder in sys.meta_path:
            find = getattr(finder, "find_spec", None)
            spec = find(fullname, path, target) if find else None
            if spec is not None:
                break
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return spec
        exec_module = spec.loader.exec_module

        def exec_and_bind(module):
            exec_module(module)
            for name in NAMES:
                sub = sys.modules.get(f"scipy.linalg.{name}")
                if sub is not None and not hasattr(module, name):
                    setattr(module, name, sub)

        spec.loader.exec_module = exec_and_bind
        return spec


def preload() -> bool:
    """Load ``scipy.linalg.cython_blas`` / ``cython_lapack`` without the ``scipy.linalg`` package.

    Returns whether the modules are now in ``sys.modules`` (also when ``scipy.linalg`` was
    already imported). Safe to call more than once; never raises."""
    if all(f"scipy.linalg.{n}" in sys.modules for n in NAMES):
        STATE.update(preloaded=True)
        return True
    try:
        spec = importlib.util.find_spec("scipy")
        if spec is None or not spec.submodule_search_locations:
            STATE.update(reason="scipy not installed")
            return False
        folder = os.path.join(list(spec.submodule_search_locations)[0], "linalg")
        files = {}
        for name in NAMES:
            for suffix in importlib.machinery.EXTENSION_SUFFIXES:
                f = os.path.join(folder, name + suffix)
                if os.path.isfile(f):
                    files[name] = f
                    break
            else:
                STATE.update(reason=f"no extension module for scipy.linalg.{name} in {folder}")
                return False
        import scipy  # noqa: F401  (the parent package: cheap, and the modules' __package__ names it)

        if "scipy.linalg" not in sys.modules and not any(isinstance(x, _SetSubmodules) for x in sys.meta_path):
            sys.meta_path.insert(0, _SetSubmodules())
        for name, f in files.items():
            full = f"scipy.linalg.{name}"
            if full in sys.modules:
                continue
            sub_spec = importlib.util.spec_from_file_location(full, f)
            module = importlib.util.module_from_spec(sub_spec)
            sys.modules[full] = module
            try:
                sub_spec.loader.exec_module(module)
            except BaseException:
                del sys.modules[full]
                raise
        STATE.update(preloaded=True, reason="")
        return True
    except Exception as exc:  # another SciPy: leave the normal import in place
        STATE.update(reason=f"{type(exc).__name__}: {exc}")
        return False

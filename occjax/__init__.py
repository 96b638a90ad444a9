"""occjax: camera-based visible-light positioning (2FSOOK optical camera communication) in JAX.

Main entry points (imported on first use, so ``import occjax`` itself stays cheap)::

    rec = occjax.read_recording("rec/")            # validated recording (occjax.io.Recording)
    dec = occjax.decode_recording(rec)             # LED IDs and image points per frame
    res = occjax.locate_recording(rec)             # position (+ sigma) per frame
    occjax.fit_recordings(["rec/"], "out/")        # batch fit (occjax.fit.fit): CSV/NPZ per frame
    occjax.Simulation(occjax.get_scenario("paper-table3"), 36, seed=0).write("sim/")

See docs/tutorial.md for a walk through the Python API and ``occjax --help`` for the CLI.

JAX settings (process-wide): occjax estimates in float64, so when JAX is imported (by occjax or
by your code, after ``import occjax``; at once if it was imported before) occjax turns on
``jax_enable_x64`` and a persistent compilation cache in ``~/.cache/occjax/jax`` (programs that
take over 0.5 s to compile, yours included). Environment variables:
``OCCJAX_JAX_CACHE=""`` leaves the cache off (or ``OCCJAX_JAX_CACHE=DIR`` puts it elsewhere);
``OCCJAX_X64=0`` leaves ``jax_enable_x64`` as you set it (occjax's solvers are only accurate
with it on). With the cache on, ``jax_persistent_cache_enable_xla_caches`` is set to ``""`` (unless
``JAX_PERSISTENT_CACHE_ENABLE_XLA_CACHES`` is set): jax's default (a GPU autotuning cache in the
cache dir) makes every cache key depend on the cache's path, so that the executables shipped with
occjax (:mod:`occjax.shipped`) could never hit. :func:`jax_settings` reports what was applied.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import os
import sys

__version__ = "0.1.0"

# public name -> module that defines it, or (module, name there) (resolved lazily by __getattr__).
# No export may share a name with a subpackage (``occjax.fit`` is the package: importing it sets
# the package attribute), hence ``fit_recordings`` for ``occjax.fit.fit``.
_EXPORTS = {
    "Recording": "occjax.io",
    "RecordingError": "occjax.io",
    "FrameError": "occjax.io",
    "read_recording": "occjax.io",
    "write_recording": "occjax.io",
    "decode_recording": "occjax.decode",
    "DecodeResult": "occjax.decode",
    "locate_recording": "occjax.locate",
    "LocateResult": "occjax.locate",
    "calibrate_focal": "occjax.calibrate",
    "load_calibration": "occjax.calibrate",
    "write_calibration": "occjax.calibrate",
    "fit_recordings": ("occjax.fit", "fit"),
    "import_capture": "occjax.importer",
    "Simulation": "occjax.sim.simulation",
    "get_scenario": "occjax.sim.scenarios",
    "SCENARIOS": "occjax.sim.scenarios",
    "run_study": "occjax.study.run",
    "LineCode": "occjax.protocol",
    "Rig": "occjax.rig",
}
__all__ = sorted(_EXPORTS) + ["jax_settings", "__version__"]

_applied: dict = {}


def _configure_jax(jax) -> None:
    """Apply occjax's JAX settings (see the module docstring); idempotent."""
    if _applied:
        return
    if os.environ.get("OCCJAX_X64", "1") != "0":
        jax.config.update("jax_enable_x64", True)
        _applied["jax_enable_x64"] = True
    cache = os.environ.get("OCCJAX_JAX_CACHE", os.path.join(os.path.expanduser("~"), ".cache", "occjax", "jax"))
    if cache:
        try:
            jax.config.update("jax_compilation_cache_dir", cache)
            jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
            _applied["jax_compilation_cache_dir"] = cache
            if "JAX_PERSISTENT_CACHE_ENABLE_XLA_CACHES" not in os.environ:
                # jax's default puts the path of a GPU autotuning cache inside the cache dir into
                # every program's compile options, so every cache key (CPU too) depends on the
                # cache's path: an entry copied to another cache (occjax.shipped) never hits
                jax.config.update("jax_persistent_cache_enable_xla_caches", "")
                _applied["jax_persistent_cache_enable_xla_caches"] = ""
        except Exception:  # an old jax without the persistent cache: compile every time
            pass
    _applied.setdefault("configured", True)


def jax_settings() -> dict:
    """The JAX settings occjax applied ({} when JAX has not been imported yet)."""
    return {k: v for k, v in _applied.items() if k != "configured"}


class _JaxImportHook(importlib.abc.MetaPathFinder):
    """Configures JAX right after its own ``__init__`` ran, whoever imports it first."""

    def find_spec(self, name, path=None, target=None):
        if name != "jax":
            return None
        sys.meta_path.remove(self)  # one shot; the real finders locate jax
        spec = importlib.util.find_spec("jax")
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return spec
        run = spec.loader.exec_module

        def exec_module(module):
            run(module)
            _configure_jax(module)

        spec.loader.exec_module = exec_module
        return spec


if "jax" in sys.modules:
    _configure_jax(sys.modules["jax"])
else:
    sys.meta_path.insert(0, _JaxImportHook())


def __getattr__(name: str):
    target = _EXPORTS.get(name)
    if target is None:
        raise AttributeError(f"module 'occjax' has no attribute {name!r}")
    module, attr = target if isinstance(target, tuple) else (target, name)
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))

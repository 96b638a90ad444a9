"""occjax: camera-based visible-light positioning (2FSOOK optical camera communication) in JAX."""

import os

import jax

jax.config.update("jax_enable_x64", True)
# Compiled solvers are cached on disk so the CLI does not re-compile on every run
# (set OCCJAX_JAX_CACHE="" to disable).
_cache = os.environ.get("OCCJAX_JAX_CACHE", os.path.join(os.path.expanduser("~"), ".cache", "occjax", "jax"))
if _cache:
    try:
        jax.config.update("jax_compilation_cache_dir", _cache)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    except Exception:  # an old jax without the persistent cache: compile every time
        pass

__version__ = "0.1.0"

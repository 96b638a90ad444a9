"""occjax: camera-based visible-light positioning (2FSOOK optical camera communication) in JAX."""

import jax

jax.config.update("jax_enable_x64", True)

__version__ = "0.1.0"

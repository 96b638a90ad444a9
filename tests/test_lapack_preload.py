"""occjax.lapack_preload: jaxlib's LAPACK kernels run without the scipy.linalg package imported,
give the same numbers, and a later import of scipy.linalg still works in full."""

import json
import subprocess
import sys

CHILD = r"""
import json, sys
import numpy as np
import occjax.compiled  # (preloads the LAPACK modules)
from occjax import lapack_preload
import jax, jax.numpy as jnp
rng = np.random.default_rng(0)
A = rng.normal(size=(5, 5)); A = A @ A.T + 5 * np.eye(5); b = rng.normal(size=5)
x = np.asarray(jnp.linalg.solve(A, b))
L = np.asarray(jnp.linalg.cholesky(A))
w = np.asarray(jnp.linalg.eigh(A)[0])
before = "scipy.linalg" in sys.modules
import scipy.linalg, scipy.optimize
from scipy.linalg import cython_lapack
out = {
    "preloaded": lapack_preload.STATE["preloaded"], "linalg_before": before,
    "solve": float(np.max(np.abs(A @ x - b))), "chol": float(np.max(np.abs(L @ L.T - A))),
    "eigh": float(np.max(np.abs(w - np.linalg.eigvalsh(A)))),
    "same_module": scipy.linalg.cython_lapack is sys.modules["scipy.linalg.cython_lapack"]
    and scipy.linalg.cython_blas is sys.modules["scipy.linalg.cython_blas"] and cython_lapack is scipy.linalg.cython_lapack,
    "scipy_solve": float(np.max(np.abs(scipy.linalg.solve(A, b) - x))),
    "lsap": scipy.optimize.linear_sum_assignment(-np.eye(3))[1].tolist(),
}
print(json.dumps(out))
"""


def test_lapack_without_scipy_linalg_then_scipy_linalg_in_full():
    r = subprocess.run([sys.executable, "-c", CHILD], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["preloaded"] and not out["linalg_before"]  # three LAPACK programs ran, no scipy.linalg
    assert out["solve"] < 1e-12 and out["chol"] < 1e-12 and out["eigh"] < 1e-12
    assert out["same_module"] and out["scipy_solve"] < 1e-12 and out["lsap"] == [0, 1, 2]

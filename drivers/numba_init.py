"""numba's extension hook for the bench (the ``numba_extensions`` entry point ``init``
of pyproject.toml), which numba runs once, before the first compile or cache load of a
process.

numba's array math checks at import that it has a BLAS by importing
``scipy.linalg.cython_blas``, and Python imports the whole ``scipy.linalg`` package
first (its solvers, decompositions and array-API layer): 0.1-0.2 s of CPU in every
process that runs a compiled kernel, for one extension module. The kernels need that
module only (their matrix products call BLAS through it), so ``init`` loads it from its
file alone, under its own name. ``import scipy.linalg`` later still works, and so do
``import scipy.linalg.cython_blas`` and ``from scipy.linalg import cython_blas``; only the
attribute ``scipy.linalg.cython_blas`` of a package imported after that is missing.
"""

from __future__ import annotations

import importlib.machinery
import importlib.util
import os
import sys

BLAS_MODULE = "scipy.linalg.cython_blas"


def init() -> None:
    """Load ``scipy.linalg.cython_blas`` without ``scipy.linalg`` (nothing when either
    is loaded already, or when scipy is laid out otherwise)."""
    if BLAS_MODULE in sys.modules or "scipy.linalg" in sys.modules:
        return
    try:
        import scipy
    except ImportError:  # numba's own check then says what is missing
        return
    folder = os.path.join(os.path.dirname(scipy.__file__ or ""), "linalg")
    spec = importlib.machinery.PathFinder.find_spec(BLAS_MODULE, [folder])
    if spec is None or not isinstance(spec.loader, importlib.machinery.ExtensionFileLoader):
        return
    module = importlib.util.module_from_spec(spec)
    sys.modules[BLAS_MODULE] = module
    try:
        spec.loader.exec_module(module)
    except Exception:  # noqa: BLE001 - then numba imports scipy.linalg as it would
        del sys.modules[BLAS_MODULE]

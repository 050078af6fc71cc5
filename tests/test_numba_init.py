"""numba's extension hook (drivers/numba_init.py): a process's first compiled kernel
loads BLAS without importing scipy.linalg, and its matrix products are still numpy's;
scipy.linalg imported afterwards works as ever."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_PROBE = """
import sys
import numpy as np
from numba import njit

@njit(cache=False)
def product(a, b):
    return a @ b

a = np.arange(16.0).reshape(4, 4) / 7.0
same = bool(np.array_equal(product(a, a.T), a @ a.T))
without = "scipy.linalg" not in sys.modules
import scipy.linalg
from scipy.linalg import cython_blas
from scipy.stats import chi2
expm_ok = bool(np.allclose(scipy.linalg.expm(np.zeros((2, 2))), np.eye(2)))
print(f"product: {same} | without scipy.linalg: {without} | "
      f"blas: {cython_blas is sys.modules['scipy.linalg.cython_blas']} | expm: {expm_ok} | "
      f"chi2: {chi2.ppf(0.5, 2):.4f}")
"""


def test_the_first_kernel_loads_blas_alone_and_scipy_linalg_still_works():
    p = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True,
                       cwd=ROOT, timeout=300)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == ("product: True | without scipy.linalg: True | blas: True | "
                                "expm: True | chi2: 1.3863"), (p.stdout, p.stderr)
    assert "Warning" not in p.stderr, p.stderr

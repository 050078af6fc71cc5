"""rins-bench: test-bench controller for rotating FOG inertial navigation systems."""

import os

__version__ = "0.1.0"

# The bench's matrices are small (filter states, rotations): a BLAS thread pool gains
# nothing on them and spins on the cores the runner and the simulated devices need. Read
# by OpenBLAS when numpy (and scipy.linalg) load, so set before either is imported; an
# explicit setting in the environment wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

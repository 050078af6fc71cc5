"""Quantisation with the rounding remainder carried into the next sample.

The integer outputs of a run sum to the rounded running total of the true increments,
so quantisation noise stays within half an LSB in the integral and never becomes drift.
"""

from __future__ import annotations

import numpy as np


class CarryQuantizer:
    """Rounds (n, k) increments to integer LSB counts, carrying each remainder."""

    def __init__(self, lsb: float | np.ndarray, width: int) -> None:
        self.lsb = np.asarray(lsb, dtype=np.float64)
        self.residual = np.zeros(width)   # in LSB units, always within [-0.5, 0.5]

    def __call__(self, values: np.ndarray) -> np.ndarray:
        units = np.atleast_2d(np.asarray(values, dtype=np.float64)) / self.lsb
        if not len(units):
            return np.zeros(units.shape, dtype=np.int64)
        total = np.cumsum(units, axis=0) + self.residual
        rounded = np.rint(total)
        counts = np.diff(rounded, axis=0, prepend=np.zeros((1, units.shape[1])))
        self.residual = total[-1] - rounded[-1]
        return counts.astype(np.int64)

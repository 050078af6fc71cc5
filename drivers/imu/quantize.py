"""Quantisation with the rounding remainder carried into the next sample.

The integer outputs of a run sum to the rounded running total of the true increments,
so quantisation noise stays within half an LSB in the integral and never becomes drift.

The running total is a float sum, so where a call starts changes its last bits and,
rarely, which way a sample rounds. With ``block_samples`` the totals run over fixed
blocks of samples counted from the first one, whatever the calls: the same increments
give the same counts however the stream is cut into calls.
"""

from __future__ import annotations

import math

import numpy as np


class CarryQuantizer:
    """Rounds (n, k) increments to integer LSB counts, carrying each remainder; the
    running total restarts at every call, or with ``block_samples`` at every block."""

    def __init__(self, lsb: float | np.ndarray, width: int,
                 block_samples: int | None = None) -> None:
        if block_samples is not None and block_samples < 1:
            raise ValueError(f"block_samples={block_samples}: expected at least 1")
        self.lsb = np.asarray(lsb, dtype=np.float64)
        self.residual = np.zeros(width)   # in LSB units, always within [-0.5, 0.5]
        self.block_samples = block_samples
        self._in_block = 0                # samples of the current block already done
        self._sum = np.zeros(width)       # the current block's sum so far
        self._rounded = np.zeros(width)   # its rounded running total so far

    def __call__(self, values: np.ndarray) -> np.ndarray:
        units = np.atleast_2d(np.asarray(values, dtype=np.float64)) / self.lsb
        if not len(units):
            return np.zeros(units.shape, dtype=np.int64)
        if self.block_samples is None:
            total = np.cumsum(units, axis=0) + self.residual
            rounded = np.rint(total)
            counts = np.diff(rounded, axis=0, prepend=np.zeros((1, units.shape[1])))
            self.residual = total[-1] - rounded[-1]
            return counts.astype(np.int64)
        return self._blocks(units)

    def _blocks(self, units: np.ndarray) -> np.ndarray:
        """The block running totals: each block summed in order from its first sample
        (a block that a call ends inside goes on in the next call, bit for bit)."""
        block, n = int(self.block_samples or 1), len(units)
        counts = np.empty(units.shape, dtype=np.int64)
        done = 0
        if self._in_block:  # finish the block the last call ended inside
            done = min(block - self._in_block, n)
            counts[:done] = self._part(units[:done], block)
        whole = (n - done) // block
        if whole:
            end = done + whole * block
            counts[done:end] = self._whole(units[done:end].reshape(whole, block, -1))
            done = end
        if done < n:
            counts[done:] = self._part(units[done:], block)
        return counts

    def _part(self, part: np.ndarray, block: int) -> np.ndarray:
        """Samples within one block, going on from the block's sum so far."""
        # the sum goes on from the block's sum so far, added in the same order
        sums = np.cumsum(np.vstack([self._sum, part]), axis=0)[1:]
        rounded = np.rint(sums + self.residual)
        counts = np.diff(rounded, axis=0, prepend=self._rounded[None])
        self._in_block += len(part)
        if self._in_block == block:
            self.residual = sums[-1] + self.residual - rounded[-1]
            self._in_block = 0
            self._sum, self._rounded = np.zeros_like(self._sum), np.zeros_like(self._sum)
        else:
            self._sum, self._rounded = sums[-1], rounded[-1]
        return counts.astype(np.int64)

    def _whole(self, blocks: np.ndarray) -> np.ndarray:
        """(m, block, k) whole blocks: the sums at once, the remainder from block to
        block in float arithmetic (the same operations as one block at a time)."""
        sums = np.cumsum(blocks, axis=1)
        starts = np.empty((len(blocks), blocks.shape[2]))
        res = self.residual.tolist()
        for b, last in enumerate(sums[:, -1, :].tolist()):
            starts[b] = res
            res = [t - _rint(t) for t in map(float.__add__, last, res)]
        self.residual = np.array(res)
        rounded = np.rint(sums + starts[:, None, :])
        counts = np.diff(rounded, axis=1, prepend=np.zeros((len(blocks), 1, blocks.shape[2])))
        return counts.reshape(-1, blocks.shape[2]).astype(np.int64)


def _rint(t: float) -> float:
    """``np.rint`` of a Python float (half to even; NaN and infinities unchanged)."""
    return float(round(t)) if math.isfinite(t) else t

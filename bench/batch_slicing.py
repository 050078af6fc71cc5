"""Pieces of an ImuBatch: a contiguous slice, or the samples a mask keeps."""

from __future__ import annotations

import numpy as np

from drivers.imu.base import ImuBatch


def slice_batch(batch: ImuBatch, start: int, stop: int) -> ImuBatch:
    sl = slice(start, stop)
    return ImuBatch(batch.index[sl], batch.dtheta_rad[sl], batch.dv_mps[sl],
                    batch.status[sl], batch.counter[sl], batch.temperature_c[sl],
                    batch.rate_hz)


def subset_batch(batch: ImuBatch, keep: np.ndarray) -> ImuBatch:
    return ImuBatch(batch.index[keep], batch.dtheta_rad[keep], batch.dv_mps[keep],
                    batch.status[keep], batch.counter[keep], batch.temperature_c[keep],
                    batch.rate_hz)

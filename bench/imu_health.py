"""The run's IMU health check: sample slots lost or invalid against the tolerance
(``imu.max_lost_samples + imu.max_lost_fraction x slots``), found at the very sample
where the tolerance is passed, so the run stops at the same sample however the stream
was cut into reads (a driver counts a whole read at once)."""

from __future__ import annotations

import numpy as np

from drivers.imu.base import ImuHealth


def missing_slots(index: np.ndarray, delivered_before: int) -> np.ndarray:
    """Slots lost or invalid since the stream start, at each sample of a batch whose
    first sample follows ``delivered_before`` delivered samples: a delivered sample k
    at slot i has i + 1 - k - 1 slots before it that delivered nothing."""
    return index + 1 - delivered_before - np.arange(1, index.shape[0] + 1)


def first_beyond(index: np.ndarray, delivered_before: int, max_lost_samples: int,
                 max_lost_fraction: float) -> int | None:
    """Position in the batch of the first sample at which the slots lost or invalid so
    far exceed the tolerance for the slots so far, else None."""
    n = index.shape[0]
    if n == 0:
        return None
    worst = int(index[-1]) + 1 - delivered_before - n  # missing never decreases
    if worst <= max_lost_samples + max_lost_fraction * (int(index[0]) + 1):
        return None
    slots = index + 1
    over = missing_slots(index, delivered_before) > max_lost_samples + max_lost_fraction * slots
    hits = np.flatnonzero(over)
    return int(hits[0]) if hits.size else None


def beyond_message(label: str, missing: int, slot: int, time_s: float,
                   max_lost_samples: int, max_lost_fraction: float,
                   health: ImuHealth, received_s: float) -> str:
    """The one line of a run stopped by lost or invalid samples (``health``: the
    driver's counts over the ``received_s`` of stream it has decoded)."""
    allowed = max_lost_samples + max_lost_fraction * slot
    what = f"{missing} of {slot} sample slots lost or invalid"
    bad = health.extra.get("last_invalid")
    if health.invalid_samples and bad:
        what += (f" ({health.invalid_samples} invalid in the {received_s:.2f} s received, "
                 f"the latest: {bad['sensors']} {bad['why']} at IMU time "
                 f"{bad['time_s']:.3f} s)")
    return (f"{label}: {what} by IMU time {time_s:.3f} s, beyond the tolerance of "
            f"{allowed:.0f} (imu.max_lost_samples + imu.max_lost_fraction x slots)")

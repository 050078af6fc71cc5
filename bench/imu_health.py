"""The run's IMU health check: sample slots lost or invalid against the tolerance
(``imu.max_lost_samples + imu.max_lost_fraction x slots``), found at the very sample
where the tolerance is passed, so the run stops at the same sample however the stream
was cut into reads (a driver counts a whole read at once)."""

from __future__ import annotations

import numpy as np

from drivers.imu.base import ImuHealth


def allowed_slots(slots: np.ndarray | int, max_lost_samples: int,
                  max_lost_fraction: float) -> np.ndarray | float:
    """The lost-or-invalid slots tolerated after ``slots`` slots of stream."""
    return max_lost_samples + max_lost_fraction * slots


def first_beyond(index: np.ndarray, delivered_before: int, max_lost_samples: int,
                 max_lost_fraction: float) -> tuple[int, int] | None:
    """(position in the batch, slots lost or invalid there) of the first sample at which
    the slots lost or invalid since the stream start exceed the tolerance, else None.
    The batch's first sample follows ``delivered_before`` delivered samples, so a
    delivered sample at slot i, the k-th delivered, has i - k slots before it that
    delivered nothing."""
    n = index.shape[0]
    if n == 0:
        return None
    worst = int(index[-1]) + 1 - delivered_before - n  # missing never decreases
    if worst <= allowed_slots(int(index[0]) + 1, max_lost_samples, max_lost_fraction):
        return None
    missing = index + 1 - delivered_before - np.arange(1, n + 1)
    hits = np.flatnonzero(missing > allowed_slots(index + 1, max_lost_samples,
                                                  max_lost_fraction))
    return (int(hits[0]), int(missing[hits[0]])) if hits.size else None


def beyond_message(label: str, missing: int, slot: int, time_s: float,
                   max_lost_samples: int, max_lost_fraction: float,
                   health: ImuHealth, received_s: float) -> str:
    """The one line of a run stopped by lost or invalid samples (``health``: the
    driver's counts over the ``received_s`` of stream it has decoded)."""
    allowed = allowed_slots(slot, max_lost_samples, max_lost_fraction)
    what = f"{missing} of {slot} sample slots lost or invalid"
    bad = health.extra.get("last_invalid")
    if health.invalid_samples and bad:
        what += (f" ({health.invalid_samples} invalid in the {received_s:.2f} s received, "
                 f"the latest: {bad['sensors']} {bad['why']} at IMU time "
                 f"{bad['time_s']:.3f} s)")
    return (f"{label}: {what} by IMU time {time_s:.3f} s, beyond the tolerance of "
            f"{allowed:.0f} (imu.max_lost_samples + imu.max_lost_fraction x slots)")

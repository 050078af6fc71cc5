"""The sample rates each IMU protocol runs at: one table, read by the drivers and by the
settings schema (so a config names ``imu.rate_hz`` before anything opens).

Pure data and one check: no numpy, no codec, cheap for the schema to import.
"""

from __future__ import annotations

RANGE_HZ = (100, 1000)  # every protocol: the bench's supported span
# protocols that take only some rates in RANGE_HZ (kvh1750: its =DR command's choices)
DISCRETE_HZ: dict[str, tuple[int, ...]] = {"kvh1750": (100, 200, 250, 500, 1000)}


def rate_problem(protocol: str, rate_hz: float) -> str | None:
    """What a rate of ``rate_hz`` Hz lacks for ``protocol`` ("expected ..."), or None."""
    allowed = DISCRETE_HZ.get(protocol)
    if allowed is not None:
        if float(rate_hz) not in allowed:
            return f"expected one of {', '.join(map(str, allowed))}"
        return None
    lo, hi = RANGE_HZ
    if not lo <= float(rate_hz) <= hi:
        return f"expected {lo} to {hi}"
    return None

"""The small turntable interface: two axes, inner (1, azimuth) and outer (2)."""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import IntEnum
from typing import Protocol

from drivers.errors import DeviceTimeout, UsageError

# the fault a table latches when it stopped itself because its host fell silent (the
# host watchdog): CiA 301's "life guard or heartbeat error", for scpi-table too
HOST_LOST_FAULT = 0x8130
# shorter than half a second, a pause of the host's Python (a full garbage collection,
# a busy machine) could pass for its death
MIN_WATCHDOG_S, MAX_WATCHDOG_S = 0.5, 60.0


def check_watchdog_s(watchdog_s: float) -> float:
    """A host watchdog time as a float: 0 (off), or MIN_WATCHDOG_S to MAX_WATCHDOG_S."""
    value = float(watchdog_s)
    if value != 0.0 and not MIN_WATCHDOG_S <= value <= MAX_WATCHDOG_S:
        raise UsageError(f"watchdog_s = {watchdog_s!r}: expected 0 (off) or "
                         f"{MIN_WATCHDOG_S:g} to {MAX_WATCHDOG_S:g} s")
    return value


class Axis(IntEnum):
    INNER = 1  # azimuth, about r's y (up) axis
    OUTER = 2  # about b's x (forward) axis


@dataclass(frozen=True)
class AxisLimits:
    max_rate_deg_s: float = 30.0
    max_accel_deg_s2: float = 30.0
    travel_deg: tuple[float, float] | None = None  # None: no mechanical stop


@dataclass
class AxisStatus:
    position_deg: float      # actual, unwrapped
    rate_deg_s: float        # actual
    state: str               # "InPosition" | "Moving" | "Stopped" | "Fault"
    fault_code: int = 0
    interlock: str = "Closed"  # "Closed" | "Open" | "Fault"
    mode: str = "Position"     # "Position" | "Rate" | "Off"

    @property
    def settled(self) -> bool:
        return self.state in ("InPosition", "Stopped")


class CommandLog(Protocol):
    """What a driver hands each exchange with the table to: what was sent and the reply;
    ``at_s``, the IMU time it went out, for a reading whose reply is read later (the log
    stamps the others itself)."""

    def __call__(self, sent: str, reply: str, at_s: float | None = None, /) -> None: ...


# monitoring requests on their way at once to a simulated table whose replies do not
# depend on when the host reads them (it pins each request: drivers/sim/lockstep.py)
PINNED_READINGS = 32


class Turntable(ABC):
    """A two-axis table. Every call has a timeout in the driver's I/O (default 1 s)
    and raises DeviceTimeout rather than hang; refusals raise TableError."""

    protocol: str = ""
    command_log: CommandLog | None = None
    # monitoring requests (``request_position_rate``) that may be on their way at once:
    # more than one only where a reply does not depend on when the host reads it
    readings_in_flight: int = 1

    def _allow_readings(self, pinned: bool) -> None:
        """``readings_in_flight`` for a table that pins each request (``pinned``), or not."""
        self.readings_in_flight = PINNED_READINGS if pinned else 1

    def _log(self, sent: str, reply: str, at_s: float | None = None) -> None:
        if self.command_log is None:
            return
        if at_s is None:
            self.command_log(sent, reply)
        else:
            self.command_log(sent, reply, at_s)

    @abstractmethod
    def open(self) -> None: ...

    @abstractmethod
    def close(self) -> None: ...

    @abstractmethod
    def enable(self, axis: Axis) -> None:
        """Close the interlock and select position mode."""

    @abstractmethod
    def limits(self, axis: Axis) -> AxisLimits: ...

    @abstractmethod
    def set_limits(self, axis: Axis, max_rate_deg_s: float, max_accel_deg_s2: float) -> None: ...

    @abstractmethod
    def move_to(self, axis: Axis, position_deg: float) -> None:
        """Absolute trapezoidal move at the set limits."""

    @abstractmethod
    def move_by(self, axis: Axis, delta_deg: float) -> None:
        """Relative trapezoidal move (720 deg is two turns)."""

    @abstractmethod
    def set_rate(self, axis: Axis, rate_deg_s: float) -> None:
        """Rate mode demand."""

    @abstractmethod
    def stop(self, axis: Axis) -> None:
        """Decelerate to rest at the acceleration limit, then hold."""

    @abstractmethod
    def estop(self) -> None:
        """Both axes: immediate stop, interlocks open."""

    @abstractmethod
    def status(self, axis: Axis) -> AxisStatus: ...

    def position_rate(self, axis: Axis) -> tuple[float, float]:
        """Actual (angle deg, rate deg/s) of one axis, for monitoring: ``status`` by
        default; a protocol with a cheaper read of the two overrides it."""
        st = self.status(axis)
        return st.position_deg, st.rate_deg_s

    def request_position_rate(self, axes: Sequence[Axis], at_s: float | None = None
                              ) -> Callable[[], list[tuple[float, float]]]:
        """Start the monitoring reads of ``axes`` and return what gives them, in order
        (``at_s``: the IMU time now, which their log entries carry however late they are
        read). Read at once by default; a protocol whose replies can be on their way
        meanwhile overrides it (SCPI: the queries go out now, the replies are read when
        asked)."""
        readings = [self.position_rate(axis) for axis in axes]
        return lambda: readings

    def reset_fault(self, axis: Axis) -> None:
        """Clear a latched fault of one axis (a protocol that has no such command:
        UsageError, exit 2)."""
        raise UsageError(f"'reset' is not available over {self.protocol or 'this table'}")

    def fall_silent(self) -> None:
        """Stop feeding the host watchdog, leaving it armed, as a dead host would
        (``bench table watchdog-test``; the caller sends nothing more on this driver
        until it closes): the table should then stop by itself. Not armed: UsageError."""
        raise UsageError(f"the host watchdog is not available over "
                         f"{self.protocol or 'this table'}")

    def idn(self) -> str:
        """The table's identification string, where the protocol has one."""
        raise UsageError(f"'idn' is not available over {self.protocol or 'this table'}")

    def wait_settled(self, axis: Axis, timeout_s: float, poll_s: float = 0.02) -> AxisStatus:
        """Poll until the axis is in position or stopped (wall clock)."""
        deadline = time.monotonic() + timeout_s
        while True:
            st = self.status(axis)
            if st.settled:
                return st
            if time.monotonic() > deadline:
                raise DeviceTimeout(f"table axis {int(axis)} not settled within {timeout_s} s "
                                    f"(state {st.state}, at {st.position_deg:.4f} deg)")
            time.sleep(poll_s)

    def __enter__(self) -> Turntable:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

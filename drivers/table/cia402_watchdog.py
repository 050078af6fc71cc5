"""The host watchdog of a CiA 402 table: the bench sends a CANopen heartbeat, and each
drive is set to stop by itself when that heartbeat stops.

The runner stops the table on every way out it lives through. This covers the ways out
it does not: a ``kill -9``, a crash, a host that loses power, an unplugged cable. Each
drive consumes the host's heartbeat (CiA 301 object 0x1016). When it hears none for
``watchdog_s``, it carries out its abort connection option (CiA 402 object 0x6007),
set here to "fault signal": it decelerates to rest and latches fault 0x8130.

The heartbeat goes out from python-can's cyclic sender, not from the run's own loop. So
a busy host keeps it going, and a dead one stops it.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable

import canopen

from drivers.errors import DeviceError, TableError, UsageError
from drivers.table import cia402_od as odx
from drivers.table.base import Axis, check_watchdog_s

log = logging.getLogger(__name__)

HOST_NODE_ID = 0x7F  # the bench's node-ID on the bus: its heartbeat is COB-ID 0x77F
NMT_OPERATIONAL = 0x05  # the heartbeat's one data byte: the producer's NMT state
BEATS_PER_TIMEOUT = 4  # heartbeats sent within one watchdog time

__all__ = ["HostWatchdog", "check_watchdog_s"]
Write = Callable[..., None]  # the driver's SDO write: (axis, index, value, subindex=0)


class HostWatchdog:
    """The host's heartbeat on ``network`` and the drives' consumers: ``arm`` starts the
    heartbeat and sets the drives to watch it; ``disarm`` sets them to stop watching,
    then stops the heartbeat, so a bench that ends normally leaves no drive faulted."""

    def __init__(self, network: canopen.Network, write: Write, watchdog_s: float) -> None:
        self.network, self.write = network, write
        self.watchdog_s = watchdog_s  # checked by the driver (check_watchdog_s)
        self._task: canopen.network.PeriodicMessageTask | None = None
        self._armed: list[Axis] = []

    @property
    def consumer_entry(self) -> int:
        """0x1016:01 as written: the producer's node-ID, then the time in ms."""
        return (HOST_NODE_ID << 16) | round(self.watchdog_s * 1000.0)

    def arm(self, axes: Iterable[Axis]) -> None:
        if not self.watchdog_s:
            return
        self._task = self.network.send_periodic(
            0x700 + HOST_NODE_ID, bytes([NMT_OPERATIONAL]),
            self.watchdog_s / BEATS_PER_TIMEOUT)
        for axis in axes:
            try:
                self.write(axis, odx.ABORT_CONNECTION_OPTION, odx.ON_LOSS_FAULT)
                self.write(axis, odx.CONSUMER_HEARTBEAT, self.consumer_entry, subindex=1)
            except TableError as exc:  # a drive without the objects: say what to do
                raise TableError(f"{exc}; expected a drive that watches the host's "
                                 "heartbeat (0x1016, 0x6007), or table.watchdog_s = 0 to "
                                 "run without the host watchdog", code=exc.code) from None
            self._armed.append(axis)
        # a drive watches from the first heartbeat after its consumer time was set (CiA
        # 301): one now, so a host that dies the next moment is caught too
        self.network.send_message(0x700 + HOST_NODE_ID, bytes([NMT_OPERATIONAL]))

    def fall_silent(self) -> None:
        """The heartbeat stopped, the drives left watching for it."""
        if self._task is None:
            raise UsageError("the host watchdog is not armed (table watchdog_s = 0)")
        self._task.stop()
        self._task = None

    def disarm(self) -> None:
        """Each armed drive told to stop watching (one that does not answer is logged and
        passed), then the heartbeat stopped."""
        while self._armed:
            axis = self._armed.pop()
            try:
                self.write(axis, odx.CONSUMER_HEARTBEAT, 0, subindex=1)
            except DeviceError as exc:
                log.warning("table axis %d: host watchdog not disarmed: %s", int(axis), exc)
        if self._task is not None:
            self._task.stop()
            self._task = None

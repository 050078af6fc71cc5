"""The host watchdog of a scpi-table controller: our ``:watchdog <s>`` command
(docs/table-protocols.md). Once it is armed, the controller stops the table by itself
when the bench falls silent that long, or when the bench's connection closes.

The runner stops the table on every way out it lives through. This covers the ways out
it does not: a ``kill -9``, a crash, a host that loses power, an unplugged cable.
``Keepalive`` is a thread of the driver that sends ``:watchdog?`` whenever the bench has
sent nothing for a quarter of the watchdog time. So a run that only reads the IMU for a
long dwell keeps the table on, and a dead host does not.
"""

from __future__ import annotations

import functools
import logging
import threading
import time
from collections.abc import Callable
from typing import Any, TypeVar

from drivers.errors import DeviceError, TableError
from drivers.table.base import check_watchdog_s

log = logging.getLogger(__name__)

BEATS_PER_TIMEOUT = 4  # keepalive lines within one watchdog time, when nothing else goes
F = TypeVar("F", bound=Callable[..., Any])
__all__ = ["Keepalive", "check_watchdog_s", "locked"]


def locked(method: F) -> F:
    """Run the driver's ``method`` holding its ``_io_lock``: the keepalive's exchange and
    the run's own never interleave on the wire."""
    @functools.wraps(method)
    def wrapper(self: Any, *args: Any, **kwargs: Any) -> Any:
        with self._io_lock:
            return method(self, *args, **kwargs)
    return wrapper  # type: ignore[return-value]


class Keepalive:
    """The watchdog of the controller behind ``command`` (a line whose reply must be
    ``OK``) and ``query`` (a line and its reply), armed by ``arm`` for ``watchdog_s``.
    A thread sends ``:watchdog?`` under ``lock`` whenever nothing went out for a
    quarter of that time (``touch`` marks each write). After a query fails the thread
    stops, and the run meets the fault at its next command."""

    def __init__(self, command: Callable[[str], object], query: Callable[[str], object],
                 lock: threading.RLock, watchdog_s: float, port_url: str) -> None:
        self.command, self.query, self.lock = command, query, lock
        self.watchdog_s, self.port_url = watchdog_s, port_url
        self.period_s = watchdog_s / BEATS_PER_TIMEOUT
        self.last_s = time.monotonic()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="table-keepalive",
                                        daemon=True)

    def touch(self) -> None:
        self.last_s = time.monotonic()

    def arm(self) -> Keepalive:
        """Arm the watchdog for this connection, then start the thread; a controller
        without one is one line saying what to do."""
        try:
            self.command(f":watchdog {self.watchdog_s:g}")
        except TableError as exc:
            raise TableError(f"{exc}; expected a controller with the host watchdog "
                             "(:watchdog, docs/table-protocols.md), or table.watchdog_s = "
                             "0 to run without it", code=exc.code) from None
        self._thread.start()
        return self

    def disarm(self, timeout_s: float) -> None:
        """Stop the thread (waiting at most ``timeout_s``), then disarm; a controller
        that does not answer is logged and passed. Call it without holding ``lock``."""
        self.stop(timeout_s)
        try:
            self.command(":watchdog 0")
        except DeviceError as exc:
            log.warning("table on '%s': host watchdog not disarmed: %s", self.port_url, exc)

    def _run(self) -> None:
        while not self._stop.wait(self.period_s / 2):
            if time.monotonic() - self.last_s < self.period_s:
                continue
            with self.lock:
                if self._stop.is_set():
                    return
                try:
                    self.query(":watchdog?")
                except DeviceError as exc:
                    log.warning("table keepalive stopped: %s", exc)
                    return

    def stop(self, timeout_s: float) -> None:
        """Stop the thread and wait for it (at most ``timeout_s``: a query in progress
        ends within the driver's reply timeout). Call it without holding ``lock``."""
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout_s)

"""The life of an IMU emulator: one thread serving a ``World``'s samples, started once,
stopped and released on ``close`` (safe to call twice, and from the serving thread)."""

from __future__ import annotations

import threading
from typing import TypeVar

from drivers.sim.imu_faults import Faulter, Injection

S = TypeVar("S", bound="ImuServer")


class ImuServer:
    """A thread running ``_run`` until it ends or ``close`` stops it. A subclass sets
    ``_faulter`` and may override ``_warm`` (run before the first frame is due) and
    ``_release`` (free the port or bus)."""

    _faulter: Faulter

    def __init__(self, thread_name: str) -> None:
        self._stop = threading.Event()
        self.finished = threading.Event()   # set when ``_run`` has returned
        self._thread = threading.Thread(target=self._run, name=thread_name, daemon=True)

    @property
    def injected(self) -> Injection:
        """What the faults did, by sample slot."""
        return self._faulter.log

    def start(self: S) -> S:
        if not self._thread.is_alive() and not self.finished.is_set():
            self._warm()
            self._thread.start()
        return self

    def wait(self, timeout_s: float | None = None) -> bool:
        return self.finished.wait(timeout_s)

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(2.0)
        self._release()

    def __enter__(self: S) -> S:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _run(self) -> None:
        raise NotImplementedError

    def _warm(self) -> None:
        """Load (on a cold cache: compile) the kernels before the port serves."""

    def _release(self) -> None:
        """Free the transport."""

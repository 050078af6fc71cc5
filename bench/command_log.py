"""The turntable command log of a run: every exchange stamped with IMU time."""

from __future__ import annotations

import threading
from typing import Any


class CommandLog:
    """The table driver's ``command_log``: stamps each exchange with the current IMU
    time and hands it to the recorder (and keeps it in memory for the result)."""

    def __init__(self, recorder: Any = None) -> None:
        self.recorder = recorder
        self.t_s = 0.0
        self.entries: list[tuple[float, str, str]] = []
        self._lock = threading.Lock()

    def __call__(self, sent: str, reply: str, at_s: float | None = None, /) -> None:
        """One exchange, stamped with ``at_s`` when given (a reading read later), else
        with the IMU time now."""
        t_s = self.t_s if at_s is None else at_s
        with self._lock:
            self.entries.append((t_s, sent, reply))
        if self.recorder is not None:
            self.recorder.log_table(t_s, sent, reply)

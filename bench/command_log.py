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

    def __call__(self, sent: str, reply: str) -> None:
        with self._lock:
            self.entries.append((self.t_s, sent, reply))
        if self.recorder is not None:
            self.recorder.log_table(self.t_s, sent, reply)

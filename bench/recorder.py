"""The recorder: every raw IMU byte or CAN frame, as received, before anything decodes it.

``Recorder(out_dir)`` writes under ``out_dir/raw/``:
- ``imu.bin``: the serial byte stream, appended chunk by chunk;
- ``imu.log``: CAN frames in the candump log format (python-can ``CanutilsLogWriter``:
  one text line per frame, so a killed process leaves every complete line readable);
- ``table.log``: ``<imu_time_s> <sent> -> <reply>`` per turntable exchange;
- ``meta.json``: protocol, rate and settings (rewritten whole by ``write_meta``).
Files are append-only and flushed at least once a second (``flush_interval_s``).
"""

from __future__ import annotations

import json
import os
import threading
import time
from pathlib import Path
from typing import IO, Any


class Recorder:
    """Raw-data recorder for one run; see the module docstring."""

    def __init__(self, out_dir: str | os.PathLike, flush_interval_s: float = 0.5) -> None:
        self.raw_dir = Path(out_dir) / "raw"
        self.raw_dir.mkdir(parents=True, exist_ok=True)
        self.flush_interval_s = flush_interval_s
        self._lock = threading.Lock()
        self._imu: IO[bytes] | None = None
        self._can: Any = None  # can.CanutilsLogWriter, once the first frame comes
        self._can_file: IO[str] | None = None
        self._table = open(self.raw_dir / "table.log", "a", encoding="utf-8")  # noqa: SIM115
        self._last_flush = time.monotonic()
        self.meta: dict = {}
        self._closed = False
        self._stop = threading.Event()
        self._flusher = threading.Thread(target=self._flush_loop, name="recorder-flush",
                                         daemon=True)
        self._flusher.start()

    # -- sinks the drivers call --------------------------------------------------------
    def write_bytes(self, data: bytes) -> None:
        """Append raw serial bytes (called by the driver before decoding them)."""
        with self._lock:
            if self._imu is None:
                self._imu = open(self.raw_dir / "imu.bin", "ab")  # noqa: SIM115
            self._imu.write(data)
            self._maybe_flush()

    def write_can(self, msg) -> None:
        """Append one CAN frame (called by the driver before decoding it)."""
        with self._lock:
            if self._can is None:
                import can

                self._can_file = open(self.raw_dir / "imu.log", "a", encoding="ascii")  # noqa: SIM115
                self._can = can.CanutilsLogWriter(self._can_file, channel="imu")
            self._can.on_message_received(msg)
            self._maybe_flush()

    def log_table(self, imu_time_s: float, sent: str, reply: str) -> None:
        """One turntable exchange, stamped with IMU time."""
        with self._lock:
            self._table.write(f"{imu_time_s:.6f} {sent.strip()} -> {reply.strip()}\n")
            self._maybe_flush()

    def write_meta(self, **meta: object) -> None:
        """Protocol, rate and settings of the recording (merged, rewritten atomically)."""
        with self._lock:
            self.meta.update(meta)
            tmp = self.raw_dir / "meta.json.tmp"
            tmp.write_text(json.dumps(self.meta, indent=2, sort_keys=True, default=str))
            os.replace(tmp, self.raw_dir / "meta.json")

    # -- housekeeping -----------------------------------------------------------------
    def _maybe_flush(self) -> None:
        now = time.monotonic()
        if now - self._last_flush >= self.flush_interval_s:
            self._flush()
            self._last_flush = now

    def _flush(self) -> None:
        for f in (self._imu, self._can_file, self._table):
            if f is not None and not f.closed:
                f.flush()

    def _flush_loop(self) -> None:
        while not self._stop.wait(self.flush_interval_s):
            with self._lock:
                if not self._closed:
                    self._flush()

    def flush(self) -> None:
        with self._lock:
            self._flush()

    def close(self) -> None:
        self._stop.set()
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._flush()
            if self._can is not None:
                self._can.stop()
            for f in (self._imu, self._can_file, self._table):
                if f is not None and not f.closed:
                    f.close()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

"""The recorder: every raw IMU byte or CAN frame, as received, before anything decodes it.

``Recorder(out_dir)`` writes under ``out_dir/raw/``:
- ``imu.bin``: the serial byte stream, appended chunk by chunk;
- ``imu.log``: CAN frames in the candump log format, the lines python-can's
  ``CanutilsLogWriter`` writes (one text line per frame, so a killed process leaves
  every complete line readable; made in one pass per batch of frames);
- ``table.log``: ``<imu_time_s> <sent> -> <reply>`` per turntable exchange;
- ``meta.json``: protocol, rate and settings (rewritten whole by ``write_meta``).
Files are append-only and flushed at least once a second (``flush_interval_s``). A
``durable`` recorder (a run on real hardware) also has them synced to the disk then, by
its flushing thread, so a power loss too costs at most the last second; a simulated run
is not synced (it can be run again).
"""

from __future__ import annotations

import json
import os
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import numpy as np

from drivers import candump_log

if TYPE_CHECKING:
    from drivers.can_frames import FrameBlock

CAN_ERR_FLAG = 0x20000000  # candump's error-frame id bits (linux/can/error.h)
CAN_ERR_BUSERROR = 0x00000080
CANFD_BRS, CANFD_ESI = 0x01, 0x02  # candump's CAN FD flags


def _candump_lines(msgs: Sequence[Any], floor_s: float) -> list[str]:
    """``(time) channel id#data R|T`` per frame, as ``candump -l`` logs them: a time
    missing or before ``floor_s`` (the first frame's) is written as ``floor_s``; a
    numbered channel is ``canN``, an unnamed one ``imu``. The ``(time) channel`` part is
    made once for frames in a row with the same time and channel (a can-imu sample's
    three frames)."""
    lines: list[str] = []
    append = lines.append
    last_ts: Any = None
    last_channel: Any = None
    head = ""  # ts is never None: the first frame makes the head
    for m in msgs:
        ts = m.timestamp if m.timestamp is not None and m.timestamp >= floor_s else floor_s
        if ts != last_ts or not ts or m.channel is not last_channel:  # not ts: -0.0
            last_ts, last_channel = ts, m.channel
            head = f"({ts:f}) {_channel_name(m.channel)} "
        if not (m.is_extended_id or m.is_error_frame or m.is_remote_frame or m.is_fd):
            # a standard data frame (every can-imu frame): one format, fewer branches
            append(f"{head}{m.arbitration_id:03X}#{m.data.hex().upper()}"
                   f"{' R' if m.is_rx else ' T'}\n")
            continue
        if m.is_error_frame:
            ident, eol = f"{CAN_ERR_FLAG | CAN_ERR_BUSERROR:08X}", "\n"
        else:
            ident = f"{m.arbitration_id:08X}" if m.is_extended_id else f"{m.arbitration_id:03X}"
            eol = " R\n" if m.is_rx else " T\n"
        if m.is_remote_frame:
            append(f"{head}{ident}#R{eol}")
            continue
        fd = ""
        if m.is_fd:
            flags = (CANFD_BRS if m.bitrate_switch else 0) \
                | (CANFD_ESI if m.error_state_indicator else 0)
            fd = f"#{flags:X}"
        append(f"{head}{ident}#{fd}{m.data.hex().upper()}{eol}")
    return lines


def _candump_block(block: FrameBlock, floor_s: float) -> bytes:
    """``_candump_lines`` of a block's frames (all standard 8-byte data frames), in one
    compiled pass (drivers/candump_log.py); through their Messages when a time stamp
    needs Python's own formatting (rare: a tie, a negative or a huge time)."""
    if not len(block):
        return b""
    stamps = np.asarray(block.stamps, np.float64)
    stamps = np.where(stamps >= floor_s, stamps, floor_s)  # NaN too
    fast = candump_log.format_lines(block.ids, block.data, stamps,
                                    _channel_name(block.channel), block.is_rx)
    if fast is not None:
        return fast
    return "".join(_candump_lines(block.messages(), floor_s)).encode("ascii")


def _channel_name(channel: Any) -> str:
    """candump's name of a python-can channel: ``canN`` for a number, ``imu`` for none."""
    if channel is None:
        return "imu"
    if isinstance(channel, int) or (isinstance(channel, str) and channel.isdigit()):
        return f"can{channel}"
    return f"{channel}"


class Recorder:
    """Raw-data recorder for one run; see the module docstring."""

    def __init__(self, out_dir: str | os.PathLike, flush_interval_s: float = 0.5,
                 durable: bool = False) -> None:
        self.raw_dir = Path(out_dir) / "raw"
        self.raw_dir.mkdir(parents=True, exist_ok=True)
        self.flush_interval_s = flush_interval_s
        self.durable = durable
        self._names_synced = 0  # files whose directory entries were synced
        self._lock = threading.Lock()
        self._imu: IO[bytes] | None = None
        self._can_file: IO[bytes] | None = None  # ASCII lines
        self._can_t0: float | None = None  # the first frame's time: a floor for the rest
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

    def write_can(self, msg: Any) -> None:
        """Append one CAN frame (called by the driver before decoding it)."""
        self.write_can_frames([msg])

    def write_can_frames(self, msgs: Sequence[Any]) -> None:
        """Append CAN frames in the order received, one write for the lot: the lines of
        python-can's ``CanutilsLogWriter`` (``candump -l``), made here in one pass
        (tests/test_recorder.py checks them against python-can's own)."""
        with self._lock:
            if self._can_file is None:
                self._can_file = open(self.raw_dir / "imu.log", "ab")  # noqa: SIM115
            if self._can_t0 is None and msgs:
                self._can_t0 = msgs[0].timestamp or 0.0
            self._can_file.write("".join(_candump_lines(msgs, self._can_t0 or 0.0))
                                 .encode("ascii"))
            self._maybe_flush()

    def write_can_block(self, block: FrameBlock) -> None:
        """Append a block bus's frames (drivers/can_frames.py): the same lines as
        ``write_can_frames`` of their Messages."""
        with self._lock:
            if self._can_file is None:
                self._can_file = open(self.raw_dir / "imu.log", "ab")  # noqa: SIM115
            if self._can_t0 is None and len(block):
                self._can_t0 = float(block.stamps[0]) or 0.0
            self._can_file.write(_candump_block(block, self._can_t0 or 0.0))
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
            with open(tmp, "w", encoding="utf-8") as f:
                f.write(json.dumps(self.meta, indent=2, sort_keys=True, default=str))
                if self.durable:
                    f.flush()
                    os.fsync(f.fileno())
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
                if self._closed:
                    return
                self._flush()
                fds = [f.fileno() for f in (self._imu, self._can_file, self._table)
                       if f is not None] if self.durable else []
            self._sync(fds)

    def _sync(self, fds: list[int]) -> None:
        """Have what was flushed written to the disk: outside the lock, so the writers
        go on meanwhile (a file closed since is skipped); the directory too while it
        gains files, so that their names survive as well."""
        for fd in fds:
            try:
                os.fsync(fd)
            except OSError:  # closed (or its number reused) meanwhile: close() syncs it
                pass
        if len(fds) > self._names_synced:
            dir_fd = os.open(self.raw_dir, os.O_RDONLY)
            try:
                os.fsync(dir_fd)
            finally:
                os.close(dir_fd)
            self._names_synced = len(fds)

    def flush(self) -> None:
        with self._lock:
            self._flush()

    def close(self) -> None:
        """Flush and close the files; the flushing thread is gone on return (a process
        with no other thread may fork: bench/live_sinks.py)."""
        self._stop.set()
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._flush()
            for f in (self._imu, self._can_file, self._table):
                if f is not None and not f.closed:
                    if self.durable:
                        os.fsync(f.fileno())
                    f.close()
        self._flusher.join(1.0)

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

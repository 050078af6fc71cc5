"""What the runner hands to the session and the replay: the command log, the outcome of
a run, how an exception ends one (status, exit code), the table limits of a config,
signal handling, and feeding a recorded IMU to a chain as the runner does."""

from __future__ import annotations

import signal
import threading
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bench.errors import EXIT_ABORTED, EXIT_FAULT, EXIT_INTERNAL, EXIT_USAGE, Aborted, BenchError
from drivers.errors import DeviceError, UsageError
from drivers.imu.base import Imu, ImuBatch
from drivers.table.base import Axis, AxisLimits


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


@dataclass
class RunOutcome:
    """How a run ended, and what it produced."""

    status: str                  # completed | aborted | failed
    reason: str | None
    exit_code: int
    t_imu_s: float
    samples: int
    processing: dict = field(default_factory=dict)
    error: BaseException | None = None
    stop_failures: list[str] = field(default_factory=list)


def path_limits(cfg: dict) -> dict[Axis, AxisLimits]:
    """The table limits of the config, per axis."""
    from bench.config import axis_travel

    t = cfg["table"]
    return {axis: AxisLimits(t["max_rate_deg_s"], t["max_accel_deg_s2"],
                             axis_travel(cfg, name))
            for axis, name in ((Axis.INNER, "inner"), (Axis.OUTER, "outer"))}


def classify(exc: BaseException) -> tuple[str, int]:
    """(status, exit code) of an exception that ended a run."""
    if isinstance(exc, (Aborted, KeyboardInterrupt)):
        return "aborted", EXIT_ABORTED
    if isinstance(exc, BenchError):
        return "failed", exc.exit_code
    if isinstance(exc, UsageError):
        return "failed", EXIT_USAGE
    if isinstance(exc, DeviceError):
        return "failed", EXIT_FAULT
    return "failed", EXIT_INTERNAL


class Signals:
    """SIGINT/SIGTERM set a flag (a second SIGINT raises at once); restored on exit."""

    def __init__(self) -> None:
        self.received: str | None = None
        self._old: dict[int, Any] = {}

    def _handler(self, signum: int, frame: Any) -> None:
        if self.received is not None and signum == signal.SIGINT:
            raise KeyboardInterrupt
        self.received = signal.Signals(signum).name

    def __enter__(self) -> Signals:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handler)
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)


def slice_batch(batch: ImuBatch, start: int, stop: int) -> ImuBatch:
    sl = slice(start, stop)
    return ImuBatch(batch.index[sl], batch.dtheta_rad[sl], batch.dv_mps[sl],
                    batch.status[sl], batch.counter[sl], batch.temperature_c[sl],
                    batch.rate_hz)


def subset_batch(batch: ImuBatch, keep: np.ndarray) -> ImuBatch:
    return ImuBatch(batch.index[keep], batch.dtheta_rad[keep], batch.dv_mps[keep],
                    batch.status[keep], batch.counter[keep], batch.temperature_c[keep],
                    batch.rate_hz)


def replay_chain(imu: Imu, chain: Any, duration_s: float) -> tuple[int, float]:
    """Feed a recorded IMU to a chain as the runner did (samples inside the path only);
    return (samples fed, last IMU time)."""
    samples, t_s = 0, 0.0
    for batch in imu.batches(timeout_s=0.5):
        t_s = float(batch.time_s[-1])
        keep = batch.time_s <= duration_s + 1e-9
        fed = batch if keep.all() else subset_batch(batch, keep)
        if len(fed):
            chain.feed(fed)
            samples += len(fed)
    return samples, t_s

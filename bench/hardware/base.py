"""The bring-up of a run's devices as a context manager: a stack of things to close,
closed in reverse order on the way out, each even if another fails (a signal waits
until all are closed); and the openers of
the real IMU and table drivers, which both the real and the simulated bring-up use."""

from __future__ import annotations

import logging
from typing import Any

log = logging.getLogger("bench.hardware")


class Bringup:
    """Shared: a stack of things to close, in reverse order, each guarded."""

    imu: Any = None
    table: Any = None
    world: Any = None
    host_clock: Any = None  # the lockstep clock of a simulated wire run, else None
    imu_label: str = "IMU"

    def __init__(self) -> None:
        self._closers: list[tuple[str, Any]] = []

    def truth_at_imu_time(self, t_s: float) -> dict | None:
        """The simulated truth at an IMU time; real hardware has none."""
        return None

    def truths_at_imu_times(self, times_s: Any) -> list[dict | None]:
        """The simulated truth at each of some IMU times; real hardware has none."""
        return [None] * len(times_s)

    def keep_bias_at_imu_times(self, times_s: tuple[float, ...]) -> None:
        """Simulated hardware keeps its bias-instability state there; real has none."""
        return None

    def bias_instability_at_imu_time(self, t_s: float) -> Any:
        """(gyro drift deg/h, accel bias ug) at an IMU time, simulated only; else None."""
        return None

    def _defer(self, what: str, fn: Any) -> None:
        self._closers.append((what, fn))

    def __exit__(self, *exc: object) -> None:
        from bench.signals import PROCESS

        with PROCESS.deferred():  # a signal meanwhile is acted on once all is closed
            while self._closers:
                what, fn = self._closers.pop()
                try:
                    fn()
                except Exception as e:  # noqa: BLE001 - carry on closing the rest
                    log.warning("closing %s failed: %s", what, e)

    def _open_table(self, protocol: str, url: str, timeout_s: float,
                    command_log: Any, watchdog_s: float = 0.0) -> None:
        from drivers.table import open_table

        self.table = open_table(protocol, url, timeout_s=timeout_s, command_log=command_log,
                                sim_link=self.host_clock, watchdog_s=watchdog_s)
        self.table.open()
        self._defer("table driver", self.table.close)

    def _open_imu(self, protocol: str, url: str, baudrate: int, rate_hz: float,
                  raw_sink: Any) -> None:
        from drivers.imu import open_imu

        self.imu = open_imu(protocol, url, baudrate=baudrate, rate_hz=rate_hz,
                            raw_sink=raw_sink, sim_link=self.host_clock)
        self.imu.open()
        self._defer("IMU driver", self.imu.close)
        self.imu_label = f"IMU {protocol} on {url}"

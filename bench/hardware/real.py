"""The bring-up of real hardware: the IMU and the turntable named in ``[imu]`` and
``[table]``, opened through their drivers."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from bench.hardware.base import Bringup

if TYPE_CHECKING:
    from bench.settings import Settings


class RealHardware(Bringup):
    """The devices named in ``[imu]`` and ``[table]``."""

    def __init__(self, settings: Settings, *, raw_sink: Any = None,
                 command_log: Any = None) -> None:
        super().__init__()
        self.settings, self.raw_sink, self.command_log = settings, raw_sink, command_log

    def __enter__(self) -> RealHardware:
        ic, tc = self.settings.imu, self.settings.table
        try:
            self._open_imu(ic.protocol, ic.port, ic.baudrate, ic.rate_hz, self.raw_sink)
            self._open_table(tc.protocol, tc.port, tc.timeout_s, self.command_log,
                             tc.watchdog_s)
        except BaseException:
            self.__exit__()
            raise
        return self

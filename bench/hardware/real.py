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
            self._check_not_stopped_by_its_watchdog(tc.port)
        except BaseException:
            self.__exit__()
            raise
        return self

    def _check_not_stopped_by_its_watchdog(self, port: str) -> None:
        """A table that stopped itself when its last host fell silent keeps its fault
        latched for a person to look: the run says so in one line, before any motion."""
        from drivers.errors import TableError
        from drivers.table.base import HOST_LOST_FAULT, Axis

        assert self.table is not None
        for axis in Axis:
            if self.table.status(axis).fault_code == HOST_LOST_FAULT:
                name = axis.name.lower()
                raise TableError(
                    f"table axis {int(axis)} ({name}): fault 0x{HOST_LOST_FAULT:X} latched: "
                    "the table stopped itself when its last host fell silent (a run "
                    "killed or cut off); expected a cleared table: look at it, then "
                    f"'bench table reset {name} --port {port}'", code=5)

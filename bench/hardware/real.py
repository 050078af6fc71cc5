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
            self._check_table_ready(tc.port)
        except BaseException:
            self.__exit__()
            raise
        return self

    def _check_table_ready(self, port: str) -> None:
        """Each axis read once, before any motion; one line for what first keeps the
        table from a run. A table that stopped itself when its last host fell silent
        keeps its fault latched for a person to look (exit 4). Every path starts with
        both axes at 0 deg (a turning axis: at a whole number of turns), and the chains
        judge the motion from there: a table left elsewhere (by the last run's path, or
        by hand) would make a good IMU look wired wrong (exit 2)."""
        from drivers.errors import TableError, UsageError
        from drivers.table.base import HOST_LOST_FAULT, Axis

        assert self.table is not None
        tc = self.settings.table
        status = {axis: self.table.status(axis) for axis in Axis}
        for axis, st in status.items():  # a latched fault first, whichever the axis
            name = axis.name.lower()
            if st.fault_code == HOST_LOST_FAULT:
                raise TableError(
                    f"table axis {int(axis)} ({name}): fault 0x{HOST_LOST_FAULT:X} latched: "
                    "the table stopped itself when its last host fell silent (a run "
                    "killed or cut off); expected a cleared table: look at it, then "
                    f"'bench table reset {name} --port {port}'", code=5)
        for axis, st in status.items():
            name = axis.name.lower()
            at = st.position_deg
            off = at if tc.travel(name) is not None else (at + 180.0) % 360.0 - 180.0
            if not abs(off) <= tc.position_tolerance_deg:
                raise UsageError(
                    f"table axis {int(axis)} ({name}) at {at:.4f} deg; expected it at "
                    f"its home, 0 deg, where every path starts: 'bench table home --port "
                    f"{port}' first")

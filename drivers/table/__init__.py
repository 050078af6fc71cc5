"""Turntable drivers, chosen by protocol name (``scpi-table`` or ``cia402``)."""

from __future__ import annotations

from drivers.errors import UsageError
from drivers.replies import SimLink
from drivers.table.base import Axis, AxisLimits, AxisStatus, CommandLog, Turntable

PROTOCOLS = ("scpi-table", "cia402")

__all__ = ["PROTOCOLS", "Axis", "AxisLimits", "AxisStatus", "Turntable", "open_table"]


def open_table(protocol: str, port: str, *, timeout_s: float = 1.0,
               command_log: CommandLog | None = None,
               sim_link: SimLink | None = None, watchdog_s: float = 0.0) -> Turntable:
    """Build (not yet open) the driver for ``protocol`` on ``port``.

    ``port`` is a pyserial URL for ``scpi-table`` and ``can://iface/channel`` for
    ``cia402``. ``sim_link``: a simulated table's sync line (replies wait on the device,
    drivers/replies.py); None on real hardware. ``watchdog_s``: when not 0, the table is
    set to stop by itself if the host falls silent that long (docs/table-protocols.md);
    0 leaves a demand running after the driver is gone (``bench table``). Use it as a
    context manager, or call ``open()``.
    """
    if protocol == "scpi-table":
        from drivers.table.scpi import ScpiTable

        return ScpiTable(port, timeout_s=timeout_s, command_log=command_log,
                         sim_link=sim_link, watchdog_s=watchdog_s)
    if protocol == "cia402":
        from drivers.table.cia402 import Cia402Table

        return Cia402Table(port, timeout_s=timeout_s, command_log=command_log,
                           sim_link=sim_link, watchdog_s=watchdog_s)
    raise UsageError(f"unknown table protocol '{protocol}' "
                     f"(expected one of: {', '.join(PROTOCOLS)})")

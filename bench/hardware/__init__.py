"""Bringing a run's devices up and down: ``real`` (the devices of ``[imu]`` and
``[table]``) or ``simulated`` (one World behind wire-level emulators, or direct)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from bench.hardware.real import RealHardware
    from bench.hardware.simulated import SimHardware
    from bench.settings import Settings


def open_hardware(settings: Settings, sim: bool, *, raw_sink: Any = None,
                  command_log: Any = None) -> SimHardware | RealHardware:
    """The bring-up context manager of a run: simulated when ``sim``, else real."""
    if sim:
        from bench.hardware.simulated import SimHardware

        return SimHardware(settings, raw_sink=raw_sink, command_log=command_log)
    from bench.hardware.real import RealHardware

    return RealHardware(settings, raw_sink=raw_sink, command_log=command_log)

"""The table emulators' one view of the simulated World: every command acts on the
world's axes (drivers.sim.gimbal.SimAxis) at the world's command time, under its lock,
so the simulated IMU senses exactly what the table does. The command time is the
world's current time, or in a lockstep wire run the host clock's horizon
(``World.command_time_s``, drivers/sim/lockstep.py); timed faults fall due against it."""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager

from drivers.errors import TableError
from drivers.sim.table_common import TableFaults
from drivers.table.base import AxisStatus


class WorldTable:
    """Axis commands on a World (axis 1 inner, 2 outer)."""

    def __init__(self, world) -> None:
        self.world = world

    def note_unanswered(self) -> None:
        """A command this table will not answer (a no-reply fault): tell the lockstep host
        clock, if any, so the host's driver times out on the device's word."""
        clock = self.world.host_clock
        if clock is not None:
            clock.note_unanswered("table")

    @contextmanager
    def line(self) -> Iterator[None]:
        """While one command line is handled: the slot the host pinned it at, if it did
        (drivers/sim/lockstep_shared.py), is the table's present; taken once it is done."""
        clock = self.world.host_clock
        slot = clock.line_pin() if clock is not None else None
        self.world.line_slot = slot
        try:
            yield
        finally:
            self.world.line_slot = None
            if slot is not None:
                clock.take_line_pin()

    def now_s(self) -> float:
        """The table's present: the world's command time, s."""
        return float(self.world.command_time_s)

    def move_to(self, axis: int, deg: float) -> None:
        self.world.move_to(axis, deg)

    def move_by(self, axis: int, deg: float) -> None:
        self.world.move_by(axis, deg)

    def set_rate(self, axis: int, rate_deg_s: float) -> None:
        self.world.set_rate(axis, rate_deg_s)

    def stop(self, axis: int) -> None:
        self.world.stop(axis)

    def estop(self, axis: int | None = None) -> None:
        """Both axes (``axis=None``) or one: immediate stop, interlock open."""
        if axis is None:
            self.world.estop()
        else:
            self.world.set_interlock(axis, False)  # power off: the axis halts at once

    def status(self, axis: int) -> AxisStatus:
        return self.world.axis_status(axis)

    def limits(self, axis: int) -> tuple[float, float]:
        lim = self.world.limits(axis)
        return lim.max_rate_deg_s, lim.max_accel_deg_s2

    def travel(self, axis: int) -> tuple[float, float] | None:
        return self.world.limits(axis).travel_deg

    def hw_limits(self, axis: int) -> tuple[float, float]:
        hw = self.world.settings.table_limits
        return hw.max_rate_deg_s, hw.max_accel_deg_s2

    def set_limits(self, axis: int, rate_deg_s: float | None = None,
                   accel_deg_s2: float | None = None) -> None:
        rate, acc = self.limits(axis)
        self.world.set_limits(axis, rate if rate_deg_s is None else rate_deg_s,
                              acc if accel_deg_s2 is None else accel_deg_s2)

    def interlock(self, axis: int, closed: bool) -> None:
        self.world.set_interlock(axis, closed)

    def set_mode(self, axis: int, mode: str) -> None:
        code = self.world.axis_status(axis).fault_code
        if code:
            raise TableError(f"table axis {axis}: fault {code} latched, "
                             "clear it before a mode change", code=5)
        self.world.set_mode(axis, mode)

    def inject_fault(self, axis: int, code: int, ramp: bool = False) -> None:
        self.world.inject_fault(axis, code, ramp)

    def reset_fault(self, axis: int) -> None:
        self.world.clear_fault(axis)

    def arm(self, faults: TableFaults, takes_pins: bool | None = None) -> None:
        """Tell the lockstep host clock, if any, when the next timed fault falls due, so
        the world is not made past it ahead of the horizon (HostClock.set_barrier), and,
        given ``takes_pins``, whether this table takes the host's pinned lines (a table
        that can, only with no drill armed)."""
        clock = self.world.host_clock
        if clock is not None:
            if takes_pins is not None:
                clock.honour_pins(takes_pins and not faults.armed())
            due_s = faults.next_due_s()
            clock.set_barrier(None if due_s is None
                              else int(math.ceil(due_s * self.world.rate_hz - 1e-9)))

    def apply_faults(self, faults: TableFaults) -> list[tuple[str, int, int]]:
        """Fire the timed faults that are due (each once); returns them."""
        events = faults.due_events(self.now_s())
        for kind, axis, code in events:
            if kind == "fault":
                self.inject_fault(axis, code)
            else:
                self.interlock(axis, False)
        if events:
            self.arm(faults)
        return events

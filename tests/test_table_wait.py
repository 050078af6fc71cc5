"""``bench table ... --wait``: a table that says it is in position away from the target
is a fault (exit 4), and the axis is stopped (bench/commands/table.py). The table here
lies, as a drive with a slipping encoder or a bad home would: no simulated device we
ship does."""

from __future__ import annotations

import pytest

from bench.commands.table import _wait
from drivers.errors import TableError
from drivers.table.base import Axis, AxisStatus


class _SettledAt:
    """A table whose axes report settled at ``at_deg``; records the stops."""

    def __init__(self, at_deg: float) -> None:
        self.at_deg, self.stopped = at_deg, []

    def wait_settled(self, axis: Axis, timeout_s: float) -> None:
        pass

    def status(self, axis: Axis) -> AxisStatus:
        return AxisStatus(position_deg=self.at_deg, rate_deg_s=0.0, state="InPosition")

    def stop(self, axis: Axis) -> None:
        self.stopped.append(int(axis))


def test_in_position_away_from_the_target_is_a_fault_and_the_axes_stop():
    table = _SettledAt(0.0)
    with pytest.raises(TableError) as caught:
        _wait(table, [1], 0.5, {1: 5.0}, tolerance_deg=0.01)
    text = str(caught.value)
    assert "table axis 1: settled at 0.0000 deg, -5.0000 deg from its target 5.0000" in text
    assert "within 0.01 deg (table.position_tolerance_deg)" in text
    assert table.stopped == [1]


def test_in_position_at_the_target_within_the_tolerance_passes():
    table = _SettledAt(5.004)
    _wait(table, [1, 2], 0.5, {1: 5.0, 2: 5.0}, tolerance_deg=0.01)
    assert table.stopped == []

"""Checks shared by the turntable driver tests: a driver against its emulator over the
one simulated World, whatever the protocol; and the table rows a run records."""

from __future__ import annotations

import numpy as np
import pytest

from bench.nav.trapezoid import move_profile
from drivers.sim.world import World
from drivers.table.base import Axis, AxisLimits, Turntable


def step_to(world: World, t_s: float) -> None:
    """Advance the world to IMU time t_s (never back)."""
    n = int(round(t_s * world.rate_hz)) - world.sample_index
    assert n >= 0
    world.step(n)


def check_trapezoid_move(world: World, table: Turntable, tol_deg: float,
                         every_s: float) -> None:
    """A 30 deg move at 20 deg/s and 25 deg/s^2 read back through the driver every
    ``every_s`` of world time follows the analytic trapezoid, then is in position.
    Hand: the ramps cover 20^2/25 = 16 deg < 30, so a trapezoid of 30/20 + 20/25 = 2.3 s."""
    table.enable(Axis.INNER)
    table.set_limits(Axis.INNER, 20.0, 25.0)
    assert table.limits(Axis.INNER) == AxisLimits(20.0, 25.0)
    t0 = world.time_s
    table.move_by(Axis.INNER, 30.0)
    for t in np.arange(0.1, 2.3, every_s):
        step_to(world, t0 + t)
        st = table.status(Axis.INNER)
        ref_p, ref_v = move_profile(np.array([t]), 30.0, 20.0, 25.0)
        assert st.position_deg == pytest.approx(ref_p[0], abs=tol_deg)
        assert st.rate_deg_s == pytest.approx(ref_v[0], abs=tol_deg)
        assert st.state == "Moving"
    step_to(world, t0 + 2.3)
    st = table.status(Axis.INNER)
    assert (st.state, st.position_deg, st.rate_deg_s) == ("InPosition", 30.0, 0.0)


def check_stop_decelerates(world: World, table: Turntable, tol_deg: float,
                           at_s: tuple[float, ...]) -> None:
    """At 20 deg/s in rate mode (acc limit 20 deg/s^2), ``stop`` decelerates along
    v = 20 - 20 t (checked at ``at_s`` after it), to rest v^2 / 2a = 10 deg on."""
    table.enable(Axis.INNER)
    table.set_limits(Axis.INNER, 30.0, 20.0)
    table.set_rate(Axis.INNER, 20.0)
    step_to(world, world.time_s + 1.5)  # ramp 1 s, then 0.5 s at rate
    st = table.status(Axis.INNER)
    assert (st.rate_deg_s, st.mode) == (20.0, "Rate")
    p0, t0 = st.position_deg, world.time_s
    table.stop(Axis.INNER)
    for t in at_s:
        step_to(world, t0 + t)
        st = table.status(Axis.INNER)
        assert st.rate_deg_s == pytest.approx(20.0 - 20.0 * t, abs=tol_deg)
        assert st.position_deg - p0 == pytest.approx(20.0 * t - 10.0 * t * t, abs=tol_deg)
    step_to(world, t0 + 1.5)
    st = table.status(Axis.INNER)
    assert st.state == "Stopped" and st.rate_deg_s == 0.0
    assert st.position_deg - p0 == pytest.approx(10.0, abs=tol_deg)


class TableRows:
    """LiveView's table entry point only: the table rows a run records (t_s, axis,
    demand, actual, rate)."""

    def __init__(self) -> None:
        self.rows: list[tuple[float, int, float, float, float]] = []

    def log_table(self, t_s, axis, demand_deg, actual_deg, rate_deg_s=None):
        self.rows.append((t_s, axis, demand_deg, actual_deg, rate_deg_s))

    def __getattr__(self, name):  # the other log_* calls are not under test
        return lambda *a, **k: None

"""The turntable limits a config sets, per axis: rate, acceleration and travel; and the
bench's own bounds on any motion it commands, whatever the config."""

from __future__ import annotations

from drivers.table.base import Axis, AxisLimits

# The longest path the bench runs: a nav-trial, an alignment path then nav.duration_s
# of navigation, each at most nav.duration_s's cap of 1e6 s (bench/settings). A path
# longer than that is a mistake, not a run.
MAX_PATH_S = 2.0e6
# The least rate and acceleration a move may ask for: the scpi-table format carries 6
# decimals (drivers/table/scpi_lines.py), so 0.001 goes out as 0.001000, rounded by at
# most 0.05 %; the same floor as table.max_rate_deg_s and table.max_accel_deg_s2.
MIN_RATE_DEG_S = 1.0e-3
MIN_ACCEL_DEG_S2 = 1.0e-3
# The most table.max_rate_deg_s and table.max_accel_deg_s2 may be (the settings schema):
# no table the bench drives turns faster.
MAX_RATE_DEG_S = 1000.0
MAX_ACCEL_DEG_S2 = 1000.0
# The largest angle a path file may name: the most any axis turns in the longest path.
MAX_ANGLE_DEG = MAX_RATE_DEG_S * MAX_PATH_S


def path_limits(cfg: object) -> dict[Axis, AxisLimits]:
    """The table limits of the config, per axis."""
    from bench.settings import of

    t = of(cfg).table
    return {axis: AxisLimits(t.max_rate_deg_s, t.max_accel_deg_s2, t.travel(name))
            for axis, name in ((Axis.INNER, "inner"), (Axis.OUTER, "outer"))}


def max_demand_deg(lim: AxisLimits) -> float:
    """The largest angle a demand may name: what the axis turns at its rate limit in
    the longest path (MAX_PATH_S); beyond it, a move could not end within any run."""
    return lim.max_rate_deg_s * MAX_PATH_S

"""The turntable limits a config sets, per axis: rate, acceleration and travel."""

from __future__ import annotations

from drivers.table.base import Axis, AxisLimits


def path_limits(cfg: object) -> dict[Axis, AxisLimits]:
    """The table limits of the config, per axis."""
    from bench.settings import of

    t = of(cfg).table
    return {axis: AxisLimits(t.max_rate_deg_s, t.max_accel_deg_s2, t.travel(name))
            for axis, name in ((Axis.INNER, "inner"), (Axis.OUTER, "outer"))}

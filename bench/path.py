"""A rotation path: what to command on which axis at which IMU time, as checkable data.

The runner issues each step when IMU time reaches ``at_s``. Moves are rest-to-rest
trapezoids at the step's own rate and acceleration (set on the table before the move),
so the ideal angle history, the timing and the limits can all be checked before the
first command is sent.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bench.errors import PathLimitError
from bench.nav import trapezoid
from bench.nav.trapezoid import move_duration_s
from bench.table_limits import MAX_PATH_S, MIN_ACCEL_DEG_S2, MIN_RATE_DEG_S
from drivers.table.base import Axis, AxisLimits

MOVE_COMMANDS = ("move_by", "move_to")


@dataclass(frozen=True)
class Step:
    at_s: float
    axis: Axis
    command: str            # "move_by" | "move_to"
    value_deg: float
    max_rate_deg_s: float
    max_accel_deg_s2: float

    def duration_s(self, start_deg: float = 0.0) -> float:
        distance = self.value_deg if self.command == "move_by" else self.value_deg - start_deg
        return move_duration_s(distance, self.max_rate_deg_s, self.max_accel_deg_s2)


@dataclass
class Path:
    name: str
    duration_s: float
    steps: list[Step]
    phases: list[tuple[float, float, str]] = field(default_factory=list)
    # for error messages only: (file label, its step number of each move) of a path file
    origin: tuple[str, list[int]] | None = field(default=None, compare=False, repr=False)

    def step_label(self, i: int) -> str:
        """How an error names move ``i`` (0-based): the file's step number (from 1) when
        the path came from a file, else the move's number counted from 1."""
        if self.origin is not None and len(self.origin[1]) == len(self.steps):
            return f"{self.origin[0]} step {self.origin[1][i]}"
        return f"path {self.name!r} step {i + 1}"

    def _distances(self) -> list[float]:
        """Signed distance of each step, from the ideal position before it."""
        position = {Axis.INNER: 0.0, Axis.OUTER: 0.0}
        out = []
        for s in self.steps:
            d = s.value_deg if s.command == "move_by" else s.value_deg - position[s.axis]
            position[s.axis] += d
            out.append(d)
        return out

    def check(self, limits: dict[Axis, AxisLimits]) -> None:
        """Raise PathLimitError naming the first step that breaks a limit or overlaps,
        or a path longer than the bench runs (MAX_PATH_S)."""
        position = {Axis.INNER: 0.0, Axis.OUTER: 0.0}
        busy_until = {Axis.INNER: 0.0, Axis.OUTER: 0.0}
        for i, (s, d) in enumerate(zip(self.steps, self._distances())):
            lim = limits[s.axis]
            where = f"{self.step_label(i)} (t={s.at_s:g} s, axis {int(s.axis)})"
            if s.command not in MOVE_COMMANDS:
                raise PathLimitError(f"{where}: unknown command {s.command!r}, "
                                     f"expected one of {MOVE_COMMANDS}")
            if not (np.isfinite(s.at_s) and np.isfinite(d)):
                raise PathLimitError(f"{where}: {s.command} {s.value_deg:g} deg at "
                                     f"{s.at_s:g} s, expected finite numbers")
            if not s.max_rate_deg_s <= lim.max_rate_deg_s:
                raise PathLimitError(f"{where}: rate {s.max_rate_deg_s:g} deg/s is beyond the "
                                     f"table limit (0, {lim.max_rate_deg_s:g}] deg/s")
            if not MIN_RATE_DEG_S <= s.max_rate_deg_s:
                raise PathLimitError(
                    f"{where}: rate {s.max_rate_deg_s:g} deg/s is below the least the table's "
                    f"commands carry; expected [{MIN_RATE_DEG_S:g}, {lim.max_rate_deg_s:g}] "
                    "deg/s")
            if not s.max_accel_deg_s2 <= lim.max_accel_deg_s2:
                raise PathLimitError(
                    f"{where}: acceleration {s.max_accel_deg_s2:g} deg/s^2 is beyond the "
                    f"table limit (0, {lim.max_accel_deg_s2:g}] deg/s^2")
            if not MIN_ACCEL_DEG_S2 <= s.max_accel_deg_s2:
                raise PathLimitError(
                    f"{where}: acceleration {s.max_accel_deg_s2:g} deg/s^2 is below the least "
                    f"the table's commands carry; expected [{MIN_ACCEL_DEG_S2:g}, "
                    f"{lim.max_accel_deg_s2:g}] deg/s^2")
            if s.at_s < busy_until[s.axis] - 1e-9:
                raise PathLimitError(f"{where}: starts before the previous move on that axis "
                                     f"ends at {busy_until[s.axis]:g} s")
            position[s.axis] += d
            if lim.travel_deg is not None:
                lo, hi = lim.travel_deg
                if not lo <= position[s.axis] <= hi:
                    raise PathLimitError(f"{where}: target {position[s.axis]:g} deg is beyond "
                                         f"the travel [{lo:g}, {hi:g}] deg")
            busy_until[s.axis] = s.at_s + move_duration_s(d, s.max_rate_deg_s,
                                                          s.max_accel_deg_s2)
            if busy_until[s.axis] > MAX_PATH_S:
                raise PathLimitError(
                    f"{where}: {d:g} deg at {s.max_rate_deg_s:g} deg/s ends at "
                    f"{busy_until[s.axis]:g} s, expected a move that ends within "
                    f"{MAX_PATH_S:g} s (the longest path the bench runs)")
            if busy_until[s.axis] > self.duration_s + 1e-9:
                raise PathLimitError(f"{where}: ends at {busy_until[s.axis]:g} s, after the "
                                     f"path's duration {self.duration_s:g} s")
        label = self.origin[0] if self.origin is not None else f"path {self.name!r}"
        if not 0 < self.duration_s <= MAX_PATH_S:
            raise PathLimitError(f"{label}: duration {self.duration_s:g} s, expected "
                                 f"(0, {MAX_PATH_S:g}] s (the longest path the bench runs)")

    def _axis_tables(self) -> dict:
        """Per axis: step start times (sorted), signed distances, limits, and the ideal
        position before each step; rebuilt if the steps change."""
        key = (len(self.steps), id(self.steps))
        cached = getattr(self, "_tables", None)
        if cached is not None and cached[0] == key:
            return cached[1]
        tables = {}
        for axis in (Axis.INNER, Axis.OUTER):
            rows = sorted((s.at_s, d, s.max_rate_deg_s, s.max_accel_deg_s2)
                          for s, d in zip(self.steps, self._distances()) if s.axis == axis)
            arr = np.array(rows, dtype=float).reshape(-1, 4)
            before = np.concatenate([[0.0], np.cumsum(arr[:, 1])[:-1]]) if len(arr) else arr[:, 1]
            tables[axis] = (arr[:, 0], arr[:, 1], arr[:, 2], arr[:, 3], before)
        self._tables = (key, tables)
        return tables

    def profile_deg(self, t_s: np.ndarray, axis: Axis) -> tuple[np.ndarray, np.ndarray]:
        """Ideal angle and rate of one axis at times t: the move under way (or the last
        one) found by bisection, so a long path costs O(log steps) per time."""
        t = np.asarray(t_s, dtype=float)
        start, dist, vmax, amax, before = self._axis_tables()[axis]
        if len(start) == 0:
            return np.zeros_like(t), np.zeros_like(t)
        i = np.searchsorted(start, t, side="right") - 1
        active = i >= 0
        j = np.where(active, i, 0)
        along, speed = trapezoid.profile(t - start[j], dist[j], vmax[j], amax[j])
        angle = np.where(active, before[j] + along, 0.0)
        rate = np.where(active, speed, 0.0)
        return angle, rate

    def angles_deg(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Ideal (inner, outer) angle histories at times t, deg."""
        return self.profile_deg(t_s, Axis.INNER)[0], self.profile_deg(t_s, Axis.OUTER)[0]

    def rates_deg_s(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Ideal (inner, outer) rate histories at times t, deg/s."""
        return self.profile_deg(t_s, Axis.INNER)[1], self.profile_deg(t_s, Axis.OUTER)[1]

    def final_angles_deg(self) -> tuple[float, float]:
        total = {Axis.INNER: 0.0, Axis.OUTER: 0.0}
        for s, d in zip(self.steps, self._distances()):
            total[s.axis] += d
        return total[Axis.INNER], total[Axis.OUTER]

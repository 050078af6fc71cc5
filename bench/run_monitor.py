"""What a run shows while it goes: the progress line on the wall clock, and the Rerun
recording on the IMU-second grid (health, table demand against actual, estimates with
their sigmas, attitude, navigation errors). Display only: a chain whose ``live()`` or
``c_rn()`` fails shows nothing, and the run goes on."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from bench.contracts import Chain, LiveState, ProgressSink
from bench.path import Path
from drivers.imu.base import Imu
from drivers.table.base import Axis, Turntable

if TYPE_CHECKING:
    from bench.live import LiveView

LIVE_PERIOD_S = 0.25  # wall seconds between chain.live() calls for the progress line
RECORD_PERIOD_S = 1.0  # IMU seconds between estimate / table rows in the Rerun recording
TABLE_REST_RECORD_S = 60.0  # IMU seconds between recorded table readings of an axis at rest
DEMAND_BLOCK = 256  # recording instants whose path demand is evaluated in one call
_TOL_S = 1e-9  # IMU-time comparisons: an event is reached this close to its time


class RunMonitor:
    """The progress line and the recording of one run (``Runner`` calls ``update`` after
    each piece of a batch; ``next_record_s`` is one of its event times)."""

    def __init__(self, path: Path, imu: Imu, table: Turntable, chain: Chain,
                 progress: ProgressSink | None, live: LiveView | None) -> None:
        self.path, self.imu, self.table, self.chain = path, imu, table, chain
        self.progress, self.live = progress, live
        self.next_record_s = RECORD_PERIOD_S  # on the IMU-time grid, not a batch end
        self._last_live_wall = -1e9
        self._table_logged_s: dict[Axis, float] = {}
        self._demand: dict[Axis, tuple[int, list[float], list[float]]] = {}
        # the table reading of the next record, asked for before the piece is processed
        self._reading: tuple[float, list[tuple[Axis, float]], Callable[[], list]] | None = None

    def prepare(self, t_s: float, commanded: list[Axis]) -> None:
        """Before a piece ending at IMU time ``t_s`` is processed: if the recording is due
        there, ask the table now for the readings it will log, so the table answers
        while the chain runs (the same exchanges, at the same samples)."""
        self._reading = None
        if self.live is None or t_s < self.next_record_s - _TOL_S:
            return
        axes = []
        for axis in (Axis.INNER, Axis.OUTER):
            demand, planned_rate = self._demand_at(t_s, axis)
            # every IMU second while the plan moves the axis; at rest its reading does
            # not change (and each move's end is read and logged by _check_moves)
            quiet_s = t_s - self._table_logged_s.get(axis, -1e9)
            if axis in commanded and (planned_rate != 0.0
                                           or quiet_s >= TABLE_REST_RECORD_S):
                self._table_logged_s[axis] = t_s
                axes.append((axis, demand))
        try:
            readings = self.table.request_position_rate([axis for axis, _ in axes]) \
                if axes else list
        except Exception:  # noqa: BLE001 - the health check reports table faults
            readings = list
        self._reading = (t_s, axes, readings)

    def update(self, t_s: float, commanded: list[Axis]) -> None:
        """The progress line (wall clock) and, on the IMU-second grid, the recording."""
        now = time.monotonic()
        due_wall = now - self._last_live_wall >= LIVE_PERIOD_S
        due_record = self.live is not None and t_s >= self.next_record_s - _TOL_S
        if due_wall or due_record:
            try:
                state = self.chain.live()
            except Exception:  # noqa: BLE001 - a display problem must not stop a run
                state = {}
            if due_wall:
                self._last_live_wall = now
                if self.progress is not None:
                    self.progress.update(t_s, state)
            if due_record:
                period = RECORD_PERIOD_S
                self.next_record_s = (math.floor(t_s / period + _TOL_S) + 1) * period
                self._record_state(t_s, state, commanded)

    def _record_state(self, t_s: float, state: LiveState, commanded: list[Axis]) -> None:
        """Once per IMU second: health, table demand vs actual, estimates, attitude."""
        assert self.live is not None  # called only with a live view
        self.live.log_health(t_s, self.imu.health)
        if self._reading is None or self._reading[0] != t_s:
            self.prepare(t_s, commanded)
        assert self._reading is not None  # prepared above, with the live view on
        _, axes, readings = self._reading
        self._reading = None
        try:
            values = readings()
        except Exception:  # noqa: BLE001 - the health check reports table faults
            values = []
        for (axis, demand), (position, rate) in zip(axes, values):
            self.live.log_table(t_s, int(axis), demand, position, rate)
        self._log_state(t_s, state)

    def _demand_at(self, t_s: float, axis: Axis) -> tuple[float, float]:
        """The path's (angle, rate) of one axis now: on the recording grid from a block of
        ``DEMAND_BLOCK`` instants evaluated at once, off it (lost samples) directly."""
        k = round(t_s / RECORD_PERIOD_S)
        if abs(k * RECORD_PERIOD_S - t_s) > _TOL_S:
            (angle,), (rate,) = self.path.profile_deg(np.array([t_s]), axis)
            return float(angle), float(rate)
        block = self._demand.get(axis)
        if block is None or not block[0] <= k < block[0] + len(block[1]):
            grid = np.arange(k, k + DEMAND_BLOCK) * RECORD_PERIOD_S
            angles, rates = self.path.profile_deg(grid, axis)
            block = (k, angles.tolist(), rates.tolist())
            self._demand[axis] = block
        return block[1][k - block[0]], block[2][k - block[0]]

    def _log_state(self, t_s: float, state: LiveState) -> None:
        """Estimates with their sigmas, the attitude and navigation errors, if any."""
        assert self.live is not None  # called only with a live view
        sigma = state.get("sigma") or {}
        for group, values in (state.get("estimates") or {}).items():
            names = list(values)
            sig = [sigma.get(group, {}).get(n, float("nan")) for n in names]
            self.live.log_estimates(t_s, group, names, list(values.values()), sig)
        vel_err = state.get("vel_err_n_mps")  # the navigation chains' history keys
        if vel_err is not None:
            self.live.log_nav_error(t_s, np.asarray(vel_err, dtype=float),
                                    float(state.get("pos_err_m", float("nan"))))
        try:
            c_rn = self.chain.c_rn()
        except Exception:  # noqa: BLE001 - no attitude yet (before coarse alignment)
            c_rn = None
        if c_rn is not None:
            self.live.log_attitude(t_s, c_rn)

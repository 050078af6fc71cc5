"""What a run shows while it goes: the progress line on the wall clock, and the Rerun
recording on the IMU-second grid (health, table demand against actual, estimates with
their sigmas, attitude, navigation errors). Display only: a chain whose ``live()`` or
``c_rn()`` fails shows nothing, and the run goes on.

The recording is written at the first piece end on or past each IMU second. Only the
seconds at which a table reading is due (an axis the plan moves, or one at rest not
read for ``TABLE_REST_RECORD_S``) cut the runner's pieces (``next_cut_s``): the reading
goes out at that very sample, whatever the reads, so the table's bytes are the same
every run, while the chain is fed whole reads through the rests."""

from __future__ import annotations

import math
import time
from collections import deque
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
assert DEMAND_BLOCK > TABLE_REST_RECORD_S / RECORD_PERIOD_S  # a due reading is in a block
_TOL_S = 1e-9  # IMU-time comparisons: an event is reached this close to its time
_AXES = (Axis.INNER, Axis.OUTER)
_NEVER = -(1 << 62)  # the grid index "last read" of an axis not read yet

Reading = tuple[float, list[tuple[Axis, float]], Callable[[], list]]


class RunMonitor:
    """The progress line and the recording of one run (``Runner`` calls ``prepare``
    before and ``update`` after each piece of a batch; ``next_cut_s`` is one of its event
    times)."""

    def __init__(self, path: Path, imu: Imu, table: Turntable, chain: Chain,
                 progress: ProgressSink | None, live: LiveView | None) -> None:
        self.path, self.imu, self.table, self.chain = path, imu, table, chain
        self.progress, self.live = progress, live
        self.next_record_s = RECORD_PERIOD_S  # on the IMU-time grid, not a batch end
        self._last_live_wall = -1e9
        self._read_k: dict[Axis, int] = {}  # axis -> grid index of its last recorded reading
        self._rest_k = round(TABLE_REST_RECORD_S / RECORD_PERIOD_S)
        self._demand_k0 = 0  # first grid index of the demand block
        self._demand: dict[Axis, tuple[np.ndarray, np.ndarray]] = {}  # (angles, rates)
        # the next grid instant with a reading due: (grid index, its axes), None: to find
        self._due: tuple[int, list[Axis]] | None = None
        # the table reading of the next record, asked for before the piece is processed
        self._reading: Reading | None = None
        # readings asked for and not yet in the recording: as many as the table may have
        # on their way (Turntable.readings_in_flight), the oldest first
        self._unlogged: deque[Reading] = deque()
        self._state_logged_s: float | None = None  # IMU time of the last state recorded

    # -- the table readings on the grid ---------------------------------------------
    def next_cut_s(self, commanded: list[Axis]) -> float | None:
        """The IMU time at which the runner must end a piece for the recording: the next
        grid instant with a table reading due (None without a live view or an axis)."""
        due = self._next_due(commanded) if self.live is not None else None
        return None if due is None else due[0] * RECORD_PERIOD_S

    def _next_due(self, commanded: list[Axis]) -> tuple[int, list[Axis]] | None:
        """The first grid instant from the next record on at which an axis is due a
        reading, and those axes. An axis at rest is due every ``TABLE_REST_RECORD_S``,
        so one is due within that many instants of the next record."""
        k0 = round(self.next_record_s / RECORD_PERIOD_S)
        if self._due is not None and self._due[0] >= k0:
            return self._due
        axes = [axis for axis in _AXES if axis in commanded]
        if not axes:
            return None
        self._load_demand(k0)
        due_k: dict[Axis, int] = {}
        for axis in axes:
            rates = self._demand[axis][1][k0 - self._demand_k0:][:self._rest_k]
            moving = np.flatnonzero(rates)
            k_rest = max(k0, self._read_k.get(axis, _NEVER) + self._rest_k)
            due_k[axis] = min(k0 + int(moving[0]), k_rest) if moving.size else k_rest
        k = min(due_k.values())
        self._due = (k, [axis for axis, ka in due_k.items() if ka == k])
        return self._due

    def _load_demand(self, k: int) -> None:
        """The path's (angle, rate) of both axes at ``DEMAND_BLOCK`` grid instants from
        ``k`` on, unless the block held has ``k`` and the ``TABLE_REST_RECORD_S`` after it."""
        k0 = self._demand_k0
        if self._demand and k0 <= k and k + self._rest_k < k0 + DEMAND_BLOCK:
            return
        grid = np.arange(k, k + DEMAND_BLOCK) * RECORD_PERIOD_S
        self._demand_k0 = k
        self._demand = {axis: self.path.profile_deg(grid, axis) for axis in _AXES}

    def _demand_deg(self, t_s: float, k: int, axis: Axis) -> float:
        """The path's angle of one axis at ``t_s``, the reading of grid instant ``k``:
        from the block on the grid, off it (lost samples) directly."""
        if abs(k * RECORD_PERIOD_S - t_s) > _TOL_S:
            (angle,), _ = self.path.profile_deg(np.array([t_s]), axis)
            return float(angle)
        self._load_demand(k)
        return float(self._demand[axis][0][k - self._demand_k0])

    def prepare(self, t_s: float, commanded: list[Axis]) -> None:
        """Before a piece ending at IMU time ``t_s`` is processed: if a reading is due
        there, ask the table now, so it answers while the chain runs (the same
        exchanges, at the same samples)."""
        self._reading = None
        if self.live is None or t_s < self.next_record_s - _TOL_S:
            return
        next_due = self._next_due(commanded)
        if next_due is None or t_s < next_due[0] * RECORD_PERIOD_S - _TOL_S:
            self._reading = (t_s, [], list)
            return
        k, due = next_due
        self._due = None
        axes = [(axis, self._demand_deg(t_s, k, axis)) for axis in due]
        for axis in due:
            self._read_k[axis] = k
        try:
            readings = self.table.request_position_rate(due, t_s) if due else list
        except Exception:  # noqa: BLE001 - the health check reports table faults
            readings = list
        self._reading = (t_s, axes, readings)

    # -- the progress line and the record ----------------------------------------------
    def update(self, t_s: float, commanded: list[Axis]) -> None:
        """The progress line (wall clock) and, once an IMU second has passed, the
        recording."""
        now = time.monotonic()
        due_wall = self.progress is not None and now - self._last_live_wall >= LIVE_PERIOD_S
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
                self._record_state(t_s, state, commanded)
                period = RECORD_PERIOD_S
                self.next_record_s = (math.floor(t_s / period + _TOL_S) + 1) * period

    def show_end(self, t_s: float) -> None:
        """The progress line at the IMU time the run stopped (the periodic one may be up
        to ``LIVE_PERIOD_S`` of wall time behind)."""
        if self.progress is None:
            return
        try:
            state = self.chain.live()
        except Exception:  # noqa: BLE001 - a display problem must not stop a run
            state = {}
        self.progress.update(t_s, state)

    def _record_state(self, t_s: float, state: LiveState, commanded: list[Axis]) -> None:
        """Health, the table readings due, estimates, attitude."""
        assert self.live is not None  # called only with a live view
        self.live.log_health(t_s, self.imu.health)
        if self._reading is None or self._reading[0] != t_s:
            self.prepare(t_s, commanded)
        assert self._reading is not None  # prepared above, with the live view on
        if self._reading[1]:
            self._unlogged.append(self._reading)
        self._reading = None
        self.log_readings(max(self.table.readings_in_flight - 1, 0))
        at_s = state.get("imu_time_s", t_s)  # a chain on its thread: where it had got to
        if at_s != self._state_logged_s:
            self._state_logged_s = at_s
            self._log_state(at_s, state)

    def log_readings(self, keep: int = 0) -> None:
        """Record the table readings asked for, the oldest first, until ``keep`` are left
        (their replies may still be on their way)."""
        while len(self._unlogged) > keep:
            t_s, axes, readings = self._unlogged.popleft()
            try:
                values = readings()
            except Exception:  # noqa: BLE001 - the health check reports table faults
                values = []
            if self.live is not None:
                for (axis, demand), (position, rate) in zip(axes, values):
                    self.live.log_table(t_s, int(axis), demand, position, rate)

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

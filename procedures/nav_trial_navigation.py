"""nav-trial's navigation: the strapdown run from the alignment's attitude, with the
sensor errors compensated, in fixed blocks of samples, and its errors against the truth
(``truth_fn``, else zero velocity and the start position); ``RestPlan`` says when the
path has the table at rest, where the heading can be judged without truth."""

from __future__ import annotations

import math

import numpy as np

from bench.contracts import TruthFn
from bench.nav.attitude import ARCSEC, DEG, gimbal_dcm, heading_rad, quat_to_dcm
from bench.nav.earth import radii
from bench.nav.imu_errors import ImuErrors
from bench.nav.strapdown import NavState, navigate
from bench.path import Path
from drivers.imu.base import ImuBatch
from procedures import modulation

BLOCK_SAMPLES = 4000
SETTLE_S = 5.0  # heading without truth: only this long after a planned move has ended


class RestPlan:
    """When a path has both axes at rest (SETTLE_S after each planned move) and the
    gimbal angles there: piecewise constant, found by bisection instead of evaluating
    every move's profile at every time."""

    def __init__(self, path: Path | None) -> None:
        pos = {modulation.Axis.INNER: 0.0, modulation.Axis.OUTER: 0.0}
        spans: list[tuple[float, float]] = []
        ends: dict[modulation.Axis, list[tuple[float, float]]] = {
            modulation.Axis.INNER: [], modulation.Axis.OUTER: []}
        for st in sorted(path.steps if path is not None else [], key=lambda x: x.at_s):
            d = st.value_deg if st.command == "move_by" else st.value_deg - pos[st.axis]
            end = st.at_s + st.duration_s(pos[st.axis])
            pos[st.axis] += d
            spans.append((st.at_s, end + SETTLE_S))
            ends[st.axis].append((end, pos[st.axis]))
        self.starts = np.array([a for a, _ in spans])
        self.busy_until = np.maximum.accumulate(np.array([b for _, b in spans])) \
            if spans else np.zeros(0)
        self.ends = {ax: (np.array([e for e, _ in v]), np.array([0.0] + [q for _, q in v]))
                     for ax, v in ends.items()}

    def at_rest(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(at rest, inner deg, outer deg) at times t; angles valid where at rest."""
        k = np.searchsorted(self.starts, t, side="right") - 1
        rest = np.ones(t.shape, bool)
        busy = k >= 0
        rest[busy] = t[busy] > self.busy_until[k[busy]]
        angles = []
        for ax in (modulation.Axis.INNER, modulation.Axis.OUTER):
            end_t, after = self.ends[ax]
            angles.append(after[np.searchsorted(end_t, t, side="right")])
        return rest, angles[0], angles[1]


class NavigationChain:
    """Navigation from ``start_s`` (IMU time) with compensation, errors against truth."""

    def __init__(self, c_rn: np.ndarray, compensation: ImuErrors, position: tuple,
                 start_s: float, rate_hz: float, path: Path | None = None,
                 record_s: float = 1.0, truth_fn: TruthFn | None = None) -> None:
        self.rate_hz = float(rate_hz)
        self.start_index = int(round(start_s * self.rate_hz))
        self.compensation = compensation
        self._compensate = compensation.compensator(1.0 / self.rate_hz)
        self.path = path
        self.truth_fn = truth_fn
        lat, lon, h = position
        self.position0 = (lat, lon, h)
        self.state = NavState.at_rest(c_rn, lat, lon, h)
        self.record_every = max(1, int(round(record_s * self.rate_hz)))
        if BLOCK_SAMPLES % self.record_every and self.record_every % BLOCK_SAMPLES:
            self.record_every = max(1, math.gcd(BLOCK_SAMPLES, self.record_every))
        self._buf_g: list[np.ndarray] = []
        self._buf_a: list[np.ndarray] = []
        self._buffered = 0
        self.samples = 0
        self._rows: list[np.ndarray] = []  # (k, 7): time, vel err N U E, pos err N E, heading
        # the rows' heading errors, NaN until ``rows()`` works them out over many blocks
        # at once: (times, attitudes, truths) of the blocks since
        self._heading_due: list[tuple[np.ndarray, np.ndarray, list]] = []
        self._last_row: np.ndarray | None = None  # the newest row, for live()
        self._c_bn0: np.ndarray | None = None
        self.truth_rows = 0  # recorded rows that had the simulated truth
        self.start_truth: dict | None = None  # the truth at start_s (the alignment's)
        self._plan = RestPlan(path)

    def feed(self, batch: ImuBatch) -> None:
        if len(batch) == 0 or batch.index[-1] < self.start_index:
            return
        first = 0 if batch.index[0] >= self.start_index else int(
            np.searchsorted(batch.index, self.start_index))  # slots are increasing
        g, a = batch.dtheta_rad[first:], batch.dv_mps[first:]  # compensated per block
        self._buf_g.append(g)
        self._buf_a.append(a)
        self._buffered += g.shape[0]
        while self._buffered >= BLOCK_SAMPLES:
            self._run_block(BLOCK_SAMPLES)

    def _run_block(self, n: int) -> None:
        g, a = np.concatenate(self._buf_g), np.concatenate(self._buf_a)
        self._buf_g, self._buf_a = [g[n:]], [a[n:]]
        self._buffered -= n
        g, a = self._compensate(g[:n], a[:n])
        self.state, traj = navigate(self.state, g, a, self.rate_hz,
                                    record_every=self.record_every)
        sel = (traj.index % self.record_every == 0) & (traj.index > 0)
        if self.samples == 0:
            sel[0] = True
        idx = traj.index[sel] + self.samples
        self._record(idx, traj.q_rn[sel], traj.vel_n[sel], traj.lat_rad[sel], traj.lon_rad[sel])
        self.samples += n

    def _record(self, idx, q, vel, lat, lon) -> None:
        t = (idx + self.start_index) / self.rate_hz
        v_true = np.zeros_like(vel)
        lat_t = np.full(t.shape, self.position0[0])
        lon_t = np.full(t.shape, self.position0[1])
        truths = self.truth_fn(t) if self.truth_fn is not None else [None] * t.shape[0]
        if self.start_truth is None and len(idx) and idx[0] == 0 and truths[0] is not None:
            self.start_truth = truths[0]
        for i, tr in enumerate(truths):
            if tr is None:
                continue
            if "vel_n" in tr:
                v_true[i] = tr["vel_n"]
            lat_t[i] = tr.get("lat_rad", lat_t[i])
            lon_t[i] = tr.get("lon_rad", lon_t[i])
        rm, rn = radii(self.position0[0])
        h = self.position0[2]
        d_north = (lat - lat_t) * (rm + h)
        d_east = (lon - lon_t) * (rn + h) * math.cos(self.position0[0])
        self.truth_rows += sum(tr is not None for tr in truths)
        rows = np.column_stack([t, vel - v_true, d_north, d_east, np.full(t.shape, np.nan)])
        if len(rows):
            self._rows.append(rows)
            self._last_row = rows[-1]
            if self.path is not None or self.truth_fn is not None:
                self._heading_due.append((t, q, truths))

    def _heading_error_arcsec(self, t: np.ndarray, q: np.ndarray,
                              truths: list) -> np.ndarray:
        """The body heading against the truth's (else against the first one judged), at
        rows where the gimbal angles are known: from the truth, else where the plan has
        the table settled (it may lag its plan while it moves); NaN elsewhere."""
        at_rest, inner, outer = self._plan.at_rest(t)
        gimbal = np.array([tr is not None and "inner_deg" in tr for tr in truths], bool)
        for i in np.flatnonzero(gimbal):
            inner[i], outer[i] = truths[i]["inner_deg"], truths[i]["outer_deg"]
        judged = gimbal | at_rest
        heading = np.full(t.shape, np.nan)
        if not judged.any():
            return heading
        c_br = np.swapaxes(gimbal_dcm(inner[judged] * DEG, outer[judged] * DEG), -1, -2)
        c_bn = quat_to_dcm(q[judged]) @ c_br
        rows = [truths[i] for i in np.flatnonzero(judged)]
        ref = np.array([np.asarray(tr["c_rn"]) if tr is not None and "c_rn" in tr
                        else np.full((3, 3), np.nan) for tr in rows]) @ c_br
        ref_h = heading_rad(ref)
        own = np.isnan(ref_h)  # no true attitude: against the first row judged so
        if own.any():
            if self._c_bn0 is None:
                self._c_bn0 = c_bn[np.flatnonzero(own)[0]]
            ref_h[own] = heading_rad(self._c_bn0)
        dh = heading_rad(c_bn) - ref_h
        heading[judged] = ((dh + math.pi) % (2 * math.pi) - math.pi) / ARCSEC
        return heading

    def finish(self) -> None:
        if self._buffered:
            self._run_block(self._buffered)

    def rows(self) -> np.ndarray:
        """Every recorded row so far; the blocks are joined, and their heading errors
        worked out, once, when asked."""
        if len(self._rows) > 1:
            self._rows = [np.concatenate(self._rows)]
        if not self._rows:
            return np.zeros((0, 7))
        if self._heading_due:
            due, self._heading_due = self._heading_due, []
            t = np.concatenate([d[0] for d in due])
            q = np.concatenate([d[1] for d in due])
            truths = [tr for d in due for tr in d[2]]
            self._rows[0][-t.shape[0]:, 6] = self._heading_error_arcsec(t, q, truths)
        return self._rows[0]

    def live(self) -> dict:
        r = self._last_row
        if r is None:
            return {"phase": "navigation", "time_s": None}
        return {"phase": "navigation", "time_s": float(r[0]), "vel_err_n_mps": r[1:4].tolist(),
                "pos_err_m": float(math.hypot(r[4], r[5]))}

    def result(self) -> dict:
        self.finish()
        r = self.rows()
        if not len(r):
            return {"navigation": {"duration_s": 0.0}}
        north, east = r[:, 1], r[:, 3]
        i_n, i_e = int(np.argmax(np.abs(north))), int(np.argmax(np.abs(east)))
        nav = {
            "start_s": float(self.start_index / self.rate_hz),
            "duration_s": float(self.samples / self.rate_hz),
            "max_abs_velocity_error_mps": {"north": float(abs(north[i_n])),
                                           "east": float(abs(east[i_e]))},
            "max_velocity_error_mps": {"north": float(north[i_n]), "east": float(east[i_e])},
            "max_position_error_m": float(np.max(np.hypot(r[:, 4], r[:, 5]))),
            "final_velocity_error_mps": {"north": float(north[-1]), "east": float(east[-1])},
        }
        step = max(1, len(r) // 400)  # a light copy of the curve, for compare's figure
        nav["velocity_error_history"] = {"time_s": r[::step, 0].tolist(),
                                         "north_mps": r[::step, 1].tolist(),
                                         "east_mps": r[::step, 3].tolist()}
        finite = np.nonzero(np.isfinite(r[:, 6]))[0]
        if finite.size >= 2:
            nav["heading_drift_arcsec"] = float(r[finite[-1], 6] - r[finite[0], 6])
        nav["against_truth"] = bool(self.truth_rows == len(r))
        if self.truth_rows == len(r) and finite.size:
            nav["heading_error_arcsec"] = {"start": float(r[finite[0], 6]),
                                           "final": float(r[finite[-1], 6])}
        return {"navigation": nav}

    def history(self) -> dict:
        r = self.rows()
        return {"time_s": r[:, 0], "vel_err_n_mps": r[:, 1:4],
                "pos_err_m": np.hypot(r[:, 4], r[:, 5]), "heading_err_arcsec": r[:, 6]}

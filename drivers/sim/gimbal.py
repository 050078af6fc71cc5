"""An honest model of one simulated turntable axis (in the spirit of ophyd-async's SimMotor).

The axis motion is a list of piecewise-constant-acceleration segments
``(t0_s, angle0_deg, rate0_deg_s, accel_deg_s2)``; each segment lasts until the next one
starts and the last one (acceleration 0) lasts forever. A command at time ``t`` keeps the
history up to ``t`` and replaces the future with a new plan that starts from the actual
state at ``t`` (also while moving), so angle, rate and acceleration are analytic at any
time and the world can integrate sensor outputs over them exactly.

Behaviour (wire-protocols.md, scpi-table):
- position moves are trapezoidal (triangular when short) at the set rate and
  acceleration limits; a move that cannot stop in time (or points the other way)
  first decelerates to rest at the acceleration limit, then moves back;
- rate mode ramps to the demanded rate at the acceleration limit;
- ``stop`` decelerates at the acceleration limit, then holds;
- ``estop`` and a drive fault stop at once (the rate jumps to 0) and open the interlock;
- a demand beyond a limit is refused (``LimitExceeded``), never clipped; a demand with
  the interlock open or in the wrong mode raises ``InterlockOpen``; while a fault is
  latched every demand raises ``TableError`` code 5.
The axis powers up enabled (interlock closed, position mode) unless told otherwise.
Limit changes apply to the next demand, not to a move already under way.
"""

from __future__ import annotations

import math

import numpy as np

from drivers.errors import InterlockOpen, LimitExceeded, TableError
from drivers.table.base import AxisLimits, AxisStatus

MODES = ("Position", "Rate", "Off")
_EPS_S = 1e-12


class SimAxis:
    """One table axis: trapezoidal moves, rate mode, stop, estop, interlock, faults."""

    def __init__(self, axis: int, hw_limits: AxisLimits | None = None,
                 angle_deg: float = 0.0, t_s: float = 0.0, enabled: bool = True) -> None:
        self.axis = int(axis)
        self.hw_limits = hw_limits or AxisLimits()
        for name, value in (("max_rate_deg_s", self.hw_limits.max_rate_deg_s),
                            ("max_accel_deg_s2", self.hw_limits.max_accel_deg_s2)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"axis {self.axis} {name}={value!r} must be > 0")
        self.max_rate_deg_s = float(self.hw_limits.max_rate_deg_s)
        self.max_accel_deg_s2 = float(self.hw_limits.max_accel_deg_s2)
        self.travel_deg = self.hw_limits.travel_deg
        self._segs: list[tuple[float, float, float, float]] = [(t_s, float(angle_deg), 0.0, 0.0)]
        self._kind = "position"           # what the last demand was: position | rate | stop
        self._target_deg = float(angle_deg)
        self.interlock = "Closed" if enabled else "Open"
        self.mode = "Position" if enabled else "Off"
        self.fault_code = 0

    # ----- analytic state -------------------------------------------------------------
    def _seg_index(self, t_s: float) -> int:
        i = len(self._segs) - 1
        while i > 0 and self._segs[i][0] > t_s:
            i -= 1
        return i

    def state(self, t_s: float) -> tuple[float, float, float]:
        """(angle_deg, rate_deg_s, accel_deg_s2) at time t_s (analytic)."""
        t0, p0, v0, a = self._segs[self._seg_index(t_s)]
        tau = max(t_s - t0, 0.0)
        return p0 + v0 * tau + 0.5 * a * tau * tau, v0 + a * tau, a

    def angle_deg(self, t_s: float) -> float:
        return self.state(t_s)[0]

    def rate_deg_s(self, t_s: float) -> float:
        return self.state(t_s)[1]

    @property
    def motion_end_s(self) -> float:
        """Start of the last (unaccelerated) segment: when the current plan is done."""
        return self._segs[-1][0]

    def moving_after(self, t_s: float) -> bool:
        """Whether the axis moves at any time after t_s (a move under way, or a rate)."""
        return t_s < self.motion_end_s - _EPS_S or self._segs[-1][2] != 0.0

    def breakpoints(self, t0_s: float, t1_s: float) -> np.ndarray:
        """Segment starts strictly inside (t0_s, t1_s): where acceleration (or rate) jumps."""
        return np.array([s[0] for s in self._segs if t0_s < s[0] < t1_s])

    def segments(self, t0_s: float, t1_s: float) -> np.ndarray:
        """(m, 4) rows (t0_s, angle0_deg, rate0_deg_s, accel_deg_s2) covering [t0_s, t1_s]."""
        i0 = self._seg_index(t0_s)
        rows = [s for s in self._segs[i0:] if s[0] <= t1_s or s is self._segs[i0]]
        return np.array(rows, dtype=float).reshape(-1, 4)

    def prune(self, t_s: float) -> None:
        """Forget segments that ended before t_s (keeps memory bounded in long runs)."""
        i = self._seg_index(t_s)
        if i > 0:
            del self._segs[:i]

    # ----- status ---------------------------------------------------------------------
    def status(self, t_s: float) -> AxisStatus:
        angle, rate, _ = self.state(t_s)
        if self.fault_code:
            state = "Fault"
        elif t_s < self.motion_end_s - _EPS_S:
            state = "Moving"
        elif self._kind == "position":
            state = "InPosition"
        elif self._kind == "rate" and self._segs[-1][2] != 0.0:
            state = "Moving"
        else:
            state = "Stopped"
        return AxisStatus(position_deg=angle, rate_deg_s=rate, state=state,
                          fault_code=self.fault_code, interlock=self.interlock, mode=self.mode)

    # ----- planning -------------------------------------------------------------------
    def _replace_future(self, t_s: float,
                        plan: list[tuple[float, float]]) -> tuple[float, float, float]:
        """Cut the motion at t_s and append the plan [(duration_s, accel_deg_s2), ...];
        returns (end time, angle, rate) for the final segment that ``_finish`` adds."""
        p, v, _ = self.state(t_s)
        while self._segs and self._segs[-1][0] >= t_s - _EPS_S:
            self._segs.pop()
        t = t_s
        for duration, accel in plan:
            if duration <= 0.0:
                continue
            self._segs.append((t, p, v, accel))
            p += v * duration + 0.5 * accel * duration * duration
            v += accel * duration
            t += duration
        return t, p, v

    def _finish(self, t: float, p: float, v: float) -> None:
        self._segs.append((t, p, v, 0.0))

    @staticmethod
    def _move_plan(p0: float, v0: float, target: float, vmax: float,
                   amax: float) -> list[tuple[float, float]]:
        """[(duration, accel), ...] taking (p0, v0) to rest at target within the limits."""
        d = target - p0
        if d == 0.0 and v0 == 0.0:
            return []
        s = 1.0 if d > 0 or (d == 0.0 and v0 < 0) else -1.0
        dist = abs(d)
        u0 = s * v0  # speed towards the target (negative: moving away)
        if u0 < 0.0 or u0 * u0 / (2.0 * amax) > dist * (1.0 + 1e-12) + 1e-12:
            # cannot stop before the target (or moving away): stop first, then move back
            t_stop = abs(v0) / amax
            accel = -math.copysign(amax, v0)
            p_rest = p0 + v0 * t_stop + 0.5 * accel * t_stop * t_stop
            return [(t_stop, accel)] + SimAxis._move_plan(p_rest, 0.0, target, vmax, amax)
        plan: list[tuple[float, float]] = []
        if u0 > vmax:
            plan.append(((u0 - vmax) / amax, -s * amax))
            d_used = (u0 * u0 - vmax * vmax) / (2.0 * amax)
            v_peak = vmax
            d_acc = 0.0
        else:
            v_peak = min(vmax, math.sqrt(amax * dist + 0.5 * u0 * u0))
            plan.append(((v_peak - u0) / amax, s * amax))
            d_used = 0.0
            d_acc = (v_peak * v_peak - u0 * u0) / (2.0 * amax)
        d_dec = v_peak * v_peak / (2.0 * amax)
        d_cruise = max(dist - d_used - d_acc - d_dec, 0.0)
        if v_peak > 0:
            plan.append((d_cruise / v_peak, 0.0))
        plan.append((v_peak / amax, -s * amax))
        return plan

    # ----- checks ---------------------------------------------------------------------
    def _check_ready(self, mode: str) -> None:
        if self.fault_code:
            raise TableError(f"table axis {self.axis}: fault {self.fault_code} latched, "
                             "clear it before a new demand", code=5)
        if self.interlock != "Closed":
            raise InterlockOpen(f"table axis {self.axis}: interlock {self.interlock.lower()}, "
                                "expected closed (enable the axis first)")
        if self.mode != mode:
            raise InterlockOpen(f"table axis {self.axis}: mode {self.mode}, expected {mode}")

    def _check_travel(self, angle_deg: float) -> None:
        if self.travel_deg is not None:
            lo, hi = self.travel_deg
            if not lo - 1e-9 <= angle_deg <= hi + 1e-9:
                raise LimitExceeded(f"table axis {self.axis}: {angle_deg:g} deg is beyond the "
                                    f"travel [{lo:g}, {hi:g}] deg")

    # ----- commands (all at time t_s) -------------------------------------------------
    def set_limits(self, max_rate_deg_s: float, max_accel_deg_s2: float) -> None:
        """Motion limits for the next demands, within the hardware's."""
        hw = self.hw_limits
        if not (math.isfinite(max_rate_deg_s) and 0 < max_rate_deg_s <= hw.max_rate_deg_s):
            raise LimitExceeded(f"table axis {self.axis}: rate limit {max_rate_deg_s:g} deg/s "
                                f"is outside (0, {hw.max_rate_deg_s:g}] deg/s")
        if not (math.isfinite(max_accel_deg_s2) and 0 < max_accel_deg_s2 <= hw.max_accel_deg_s2):
            raise LimitExceeded(f"table axis {self.axis}: acceleration limit "
                                f"{max_accel_deg_s2:g} deg/s^2 is outside "
                                f"(0, {hw.max_accel_deg_s2:g}] deg/s^2")
        self.max_rate_deg_s = float(max_rate_deg_s)
        self.max_accel_deg_s2 = float(max_accel_deg_s2)

    def limits(self) -> AxisLimits:
        return AxisLimits(self.max_rate_deg_s, self.max_accel_deg_s2, self.travel_deg)

    def move_to(self, t_s: float, target_deg: float) -> float:
        """Absolute trapezoidal move from the state at t_s; returns the end time."""
        self._check_ready("Position")
        if not math.isfinite(target_deg):
            raise LimitExceeded(f"table axis {self.axis}: target {target_deg!r} is not finite")
        self._check_travel(target_deg)
        p, v, _ = self.state(t_s)
        plan = self._move_plan(p, v, float(target_deg), self.max_rate_deg_s,
                               self.max_accel_deg_s2)
        if self.travel_deg is not None:  # the stop-and-return excursion must fit too
            pp, vv = p, v
            for duration, accel in plan:
                pp += vv * duration + 0.5 * accel * duration * duration
                vv += accel * duration
                self._check_travel(pp)
        t, p_end, v_end = self._replace_future(t_s, plan)
        self._finish(t, float(target_deg), 0.0)  # snap: the rest angle is the target
        self._kind = "position"
        self._target_deg = float(target_deg)
        return t

    def move_by(self, t_s: float, delta_deg: float) -> float:
        """Relative move from the current position target (720 deg is two turns)."""
        if not math.isfinite(delta_deg):
            raise LimitExceeded(f"table axis {self.axis}: delta {delta_deg!r} is not finite")
        base = self._target_deg if self._kind == "position" else self.angle_deg(t_s)
        return self.move_to(t_s, base + float(delta_deg))

    def set_rate(self, t_s: float, rate_deg_s: float) -> float:
        """Rate mode demand: ramp at the acceleration limit; returns when it is reached."""
        self._check_ready("Rate")
        if not (math.isfinite(rate_deg_s) and abs(rate_deg_s) <= self.max_rate_deg_s):
            raise LimitExceeded(f"table axis {self.axis}: rate {rate_deg_s:g} deg/s is beyond "
                                f"the limit +-{self.max_rate_deg_s:g} deg/s")
        if self.travel_deg is not None and rate_deg_s != 0.0:
            raise LimitExceeded(f"table axis {self.axis}: rate mode needs an axis without "
                                f"travel stops (travel {self.travel_deg})")
        return self._ramp_to(t_s, float(rate_deg_s), "rate")

    def _ramp_to(self, t_s: float, rate_deg_s: float, kind: str) -> float:
        _, v, _ = self.state(t_s)
        dv = rate_deg_s - v
        plan = [(abs(dv) / self.max_accel_deg_s2, math.copysign(self.max_accel_deg_s2, dv))]
        t, p, v_end = self._replace_future(t_s, plan if dv != 0.0 else [])
        self._finish(t, p, rate_deg_s)
        self._kind = kind
        if kind == "stop":
            self._target_deg = p
        return t

    def stop(self, t_s: float) -> float:
        """Decelerate to rest at the acceleration limit, then hold; returns the rest time."""
        return self._ramp_to(t_s, 0.0, "stop")

    def _halt_now(self, t_s: float) -> None:
        p, _, _ = self.state(t_s)
        self._replace_future(t_s, [])
        self._finish(t_s, p, 0.0)
        self._kind = "stop"
        self._target_deg = p

    def estop(self, t_s: float) -> None:
        """Immediate stop (the rate jumps to zero), interlock open."""
        self._halt_now(t_s)
        if self.interlock != "Fault":
            self.interlock = "Open"

    def inject_fault(self, t_s: float, code: int, ramp: bool = False) -> None:
        """A drive fault, latched until ``clear_fault``: an immediate stop, or with
        ``ramp`` a deceleration to rest at the acceleration limit (a host lost)."""
        if int(code) <= 0:
            raise ValueError(f"fault code must be > 0, got {code!r}")
        if ramp:
            self._ramp_to(t_s, 0.0, "stop")
        else:
            self._halt_now(t_s)
        self.fault_code = int(code)
        self.interlock = "Fault"

    def clear_fault(self) -> None:
        """Unlatch the fault; the interlock stays open until ``enable``."""
        self.fault_code = 0
        if self.interlock == "Fault":
            self.interlock = "Open"

    def set_interlock(self, t_s: float, closed: bool) -> None:
        """Close or open the interlock; opening it cuts motor power (immediate stop)."""
        if closed:
            if self.fault_code:
                raise TableError(f"table axis {self.axis}: fault {self.fault_code} latched, "
                                 "clear it before closing the interlock", code=5)
            self.interlock = "Closed"
        else:
            if self.rate_deg_s(t_s) != 0.0 or t_s < self.motion_end_s:
                self._halt_now(t_s)
            if self.interlock != "Fault":
                self.interlock = "Open"

    def set_mode(self, t_s: float, mode: str) -> None:
        """Select Position, Rate or Off; a moving axis first decelerates to rest."""
        if mode not in MODES:
            raise ValueError(f"table axis {self.axis}: mode {mode!r}, expected one of {MODES}")
        if mode != self.mode and (t_s < self.motion_end_s or self._segs[-1][2] != 0.0):
            self.stop(t_s)
        self.mode = mode

    def enable(self, t_s: float) -> None:
        """Close the interlock and select position mode."""
        self.set_interlock(t_s, True)
        self.set_mode(t_s, "Position")

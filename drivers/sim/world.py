"""The simulated world: Earth, a static or disturbed base, two gimbal axes, the IMU.

``World(settings)`` is advanced incrementally with ``step(n)``; the simulated devices
(wire emulators, the direct backend) drive it live while commands arrive. Commands act
at ``command_time_s``: the world's current time (the end of the last sample stepped),
or, with a lockstep ``HostClock`` attached (simulated wire runs, drivers/sim/lockstep.py),
the clock's horizon, which the world is stepped past only while the host holds its
motion commands: then the table's present depends only on how many samples the host has
processed. A halt (stop, estop, fault, open interlock) acts at ``halt_time_s``.
Increments are the integrals of the true sensor-frame rate and specific force over each
sample slot (``_world_loop``), then the error model, noise and quantisation are applied.

Random draws all come from one ``numpy.random.Generator(seed)``, in a fixed order: at
construction the 3 sway phases, the vibration frequencies, weights and phases
(3 x components each) and the 6 initial Gauss-Markov biases; then, per sample in time
order, 12 standard normals (ARW xyz, VRW xyz, gyro GM xyz, accel GM xyz) when the
scenario has noise. So the same settings and seed give the same samples bit for bit,
however ``step`` is chunked.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from bench.nav.attitude import DEG, dcm_from_euler, gimbal_dcm
from bench.nav.earth import EARTH_RATE_RAD_S, UG_MPS2, gravity, radii
from drivers.errors import TableError
from drivers.imu.base import SampleSlots
from drivers.sim import _world_loop
from drivers.sim.gimbal import SimAxis
from drivers.sim.scenario import SimSettings
from drivers.table.base import Axis, AxisLimits, AxisStatus


@dataclass
class SimSamples(SampleSlots):
    """Measured and true increments of n sample slots, and the truth at each slot end."""

    index: np.ndarray            # (n,) int64 sample slot
    dtheta_rad: np.ndarray       # (n, 3) measured: errors + noise (+ quantisation)
    dv_mps: np.ndarray           # (n, 3)
    true_dtheta_rad: np.ndarray  # (n, 3) exact integrals of w_ir^r
    true_dv_mps: np.ndarray      # (n, 3) exact integrals of f^r
    c_rn: np.ndarray             # (n, 3, 3) C_r^n at the slot end
    inner_deg: np.ndarray        # (n,) unwrapped gimbal angles at the slot end
    outer_deg: np.ndarray
    vel_n: np.ndarray            # (n, 3) N-U-E velocity of the IMU, m/s
    lat_rad: np.ndarray
    lon_rad: np.ndarray
    height_m: np.ndarray
    rate_hz: float = 200.0


@dataclass
class Truth:
    """The true state at one instant."""

    time_s: float
    c_rn: np.ndarray
    c_bn: np.ndarray
    inner_deg: float
    outer_deg: float
    vel_n: np.ndarray
    lat_rad: float
    lon_rad: float
    height_m: float


def gauss_legendre(nodes: int) -> tuple[np.ndarray, np.ndarray]:
    """Nodes and weights on [-1, 1]."""
    x, w = np.polynomial.legendre.leggauss(int(nodes))
    return np.ascontiguousarray(x), np.ascontiguousarray(w)


def _static_constants(euler0: np.ndarray, lever: np.ndarray, lat0: float, lon0: float,
                      h0: float, rm0: float, rn0: float) -> np.ndarray:
    """Trig of the fixed base attitude, and the IMU's fixed position, gravity and Earth
    rate, used by the kernel when the base neither sways nor vibrates (``Base.geo``)."""
    h, p, r = euler0
    pn = dcm_from_euler(h, p, r) @ lever
    lat = lat0 + pn[0] / (rm0 + h0)
    hgt = h0 + pn[1]
    lon = lon0 + pn[2] / ((rn0 + h0) * math.cos(lat0))
    return np.array([math.sin(h), math.cos(h), math.sin(p), math.cos(p), math.sin(r),
                     math.cos(r), lat, lon, hgt, gravity(lat, hgt),
                     EARTH_RATE_RAD_S * math.cos(lat), EARTH_RATE_RAD_S * math.sin(lat)])


_NO_NOISE = np.zeros((0, 12))  # the kernel's "no noise draws" (never written)


class World:
    """Thread-safe simulated world; see the module docstring."""

    def __init__(self, settings: SimSettings | None = None) -> None:
        s = settings or SimSettings.from_config({})
        self.settings = s
        self._lock = threading.RLock()  # the axes, the slot counters, the kept states
        self._step_lock = threading.Lock()  # one step at a time
        self._k = 0  # slots made
        self._made = 0  # slots made or being made by the step under way
        self.rate_hz = float(s.rate_hz)
        rng = np.random.default_rng(s.seed)
        self._rng = rng
        self.axes = {Axis.INNER: SimAxis(1, s.axis_limits(1)),
                     Axis.OUTER: SimAxis(2, s.axis_limits(2))}
        # base: euler0 = [heading, pitch, roll] rad; sway rows roll, pitch, yaw
        euler0 = np.array([s.heading_deg, s.pitch_deg, s.roll_deg]) * DEG
        phases = rng.uniform(0.0, 2.0 * math.pi, 3)
        sway = np.column_stack([np.asarray(s.sway_amplitude_deg) * DEG,
                                2.0 * math.pi / np.asarray(s.sway_period_s), phases])
        nc = int(s.vibration_components)
        lo, hi = s.vibration_band_hz
        freq_hz = rng.uniform(lo, hi, 3 * nc)
        weight = rng.uniform(0.5, 1.5, 3 * nc)
        vphase = rng.uniform(0.0, 2.0 * math.pi, 3 * nc)
        vel_amp = s.vibration_rms_mps * math.sqrt(2.0) * weight / np.linalg.norm(weight)
        omega = 2.0 * math.pi * freq_hz
        lever = np.asarray(s.lever_arm_m, dtype=float).copy()
        lat0, lon0, h0 = s.latitude_deg * DEG, s.longitude_deg * DEG, float(s.height_m)
        rm0, rn0 = radii(lat0)
        self._base = _world_loop.Base(
            euler0, sway, bool(np.any(sway[:, 0] != 0.0)), lever,
            np.ascontiguousarray(np.column_stack([vel_amp / omega, omega, vphase])),
            bool(s.vibration_rms_mps > 0.0), lat0, lon0, h0, rm0, rn0,
            _static_constants(euler0, lever, lat0, lon0, h0, rm0, rn0))
        # sensor model
        e = s.errors
        dt = 1.0 / self.rate_hz
        phi = math.exp(-dt / s.bias_tau_s)
        sig_g = s.gyro_bias_instability_deg_h * DEG / 3600.0
        sig_a = s.accel_bias_instability_ug * UG_MPS2
        noise_par = np.array([
            s.gyro_arw_deg_rt_h * DEG / 60.0 * math.sqrt(dt),
            s.accel_white_ug_rt_hz * UG_MPS2 * math.sqrt(dt),
            phi, sig_g * math.sqrt(1.0 - phi * phi), sig_a * math.sqrt(1.0 - phi * phi)])
        z0 = rng.standard_normal(6)
        self._sensor = _world_loop.Sensor(
            np.ascontiguousarray(e.gyro_matrix()), np.ascontiguousarray(e.accel_matrix()),
            e.gyro_drift_rad_s(), e.accel_bias_mps2(), noise_par,
            np.concatenate([sig_g * z0[:3], sig_a * z0[3:]]),
            np.array([s.gyro_quantum_rad, s.accel_quantum_mps]), np.zeros(6))
        self._has_noise = s.has_noise
        self._keep_slots: list[int] = []          # where to keep the Gauss-Markov state
        self._kept_gm: dict[int, np.ndarray] = {}
        self._quad = _world_loop.Quadrature(*gauss_legendre(s.quadrature_nodes))
        # the kernel's tables and scratch, for one step at a time (_step_lock)
        self._work = _world_loop.work_for(self._base, self._quad, self.rate_hz)
        self.host_clock = None  # a lockstep HostClock (simulated wire runs), else None
        self.line_slot: int | None = None  # the pinned slot of the table line handled now

    # ----- time -----------------------------------------------------------------------
    @property
    def sample_index(self) -> int:
        """Slots stepped so far; the next step starts at this slot."""
        return self._k

    @property
    def time_s(self) -> float:
        """The world's current time: the end of the last sample stepped."""
        return self._k / self.rate_hz

    def attach_host_clock(self, clock) -> None:
        """Commands act at ``clock``'s horizon from now on (None: at ``time_s``)."""
        with self._lock:
            self.host_clock = clock

    @property
    def command_time_s(self) -> float:
        """When a table command acts and what a status reads: ``time_s``, or with a
        HostClock its horizon (while the table handles a line the host pinned, the slot
        it pinned it at: the horizon when it went out). The world is stepped beyond the
        horizon only during the host's hold, when no command changes the motion
        (drivers/sim/lockstep.py); a demand that would move an axis there is refused
        (``_check_not_behind``)."""
        clock = self.host_clock
        if clock is None:
            return self._made_s
        slot = self.line_slot  # a line the host pinned (WorldTable.line): its present
        return (clock.command_slot(self._made) if slot is None else slot) / self.rate_hz

    @property
    def _made_s(self) -> float:
        """The end of the slots made or being made, s: no command acts before it."""
        return self._made / self.rate_hz

    def halt_time_s(self, axis: int) -> float:
        """When a halt of ``axis`` acts: the command time, or the world's present if the
        world has been stepped beyond it (a hold) with the axis in motion there: the
        samples already made show that motion, as a real table's stop lands when it
        lands. In a lockstep run that is only an abort's stop or a drive fault; a
        timed drill has the world wait for it at the horizon (HostClock.set_barrier)."""
        t, now = self.command_time_s, self._made_s
        if now > t + 1e-12 and self._axis(axis).moving_after(t):
            return now
        return t

    def _check_not_behind(self, axis: int) -> float:
        """The command time of a demand that moves ``axis``: never behind the samples
        already stepped, which would have to show the motion (TableError code 5)."""
        t, made_s = self.command_time_s, self._made_s
        if t < made_s - 1e-12:
            raise TableError(f"simulated table axis {int(axis)}: a demand acting at world "
                             f"time {t:.6f} s, behind the samples already made up to "
                             f"{made_s:.6f} s (the host broke its lockstep hold)", code=5)
        return t

    def keep_bias_at(self, times_s: tuple[float, ...] | list[float]) -> None:
        """Keep the bias-instability (Gauss-Markov) state at these world times for
        ``bias_instability_at``; ``step`` stops there (same samples however chunked)."""
        with self._lock:
            slots = {int(round(t * self.rate_hz)) for t in times_s} | set(self._keep_slots)
            for slot in slots:
                if slot == self._k:
                    self._kept_gm[slot] = self._sensor.gm.copy()
            self._keep_slots = sorted(slot for slot in slots if slot > self._k)

    def bias_instability_at(self, t_s: float) -> tuple[np.ndarray, np.ndarray] | None:
        """(gyro drift deg/h (3,), accel bias ug (3,)): the Gauss-Markov part of the
        sensor errors at world time t_s, on top of the constant errors; None unless
        ``keep_bias_at`` asked for t_s before the world got there."""
        with self._lock:
            gm = self._kept_gm.get(int(round(t_s * self.rate_hz)))
        if gm is None:
            return None
        return gm[:3] / (DEG / 3600.0), gm[3:] / UG_MPS2

    def step(self, n: int) -> SimSamples:
        """Advance n sample slots and return their increments and truth. One step at a
        time; the world's lock is not held while the kernel runs, so a table command or
        status is answered meanwhile (it acts at or after the slots being made)."""
        n = int(n)
        if n < 0:
            raise ValueError(f"step(n={n}): n must be >= 0")
        with self._step_lock:
            with self._lock:
                cuts = [slot - self._k for slot in self._keep_slots if slot <= self._k + n]
            if not cuts:
                return self._step(n)
            parts, done = [], 0
            for cut in cuts:
                parts.append(self._step(cut - done))
                done = cut
                with self._lock:
                    self._kept_gm[self._k] = self._sensor.gm.copy()
            with self._lock:
                self._keep_slots = [slot for slot in self._keep_slots if slot > self._k]
            parts.append(self._step(n - done))
            joined: dict[str, Any] = {
                f.name: (np.concatenate([getattr(q, f.name) for q in parts])
                         if f.name != "rate_hz" else self.rate_hz) for f in fields(SimSamples)}
            return SimSamples(**joined)

    def _step(self, n: int) -> SimSamples:
        with self._lock:
            k0 = self._k
            t0, t1 = k0 / self.rate_hz, (k0 + n) / self.rate_hz
            seg_i = self._kernel_segments(Axis.INNER, t0, t1)
            seg_o = self._kernel_segments(Axis.OUTER, t0, t1)
            self._made = k0 + n  # no command acts before this (command_time_s, halt_time_s)
        z = self._rng.standard_normal((n, 12)) if self._has_noise else _NO_NOISE
        true_dth, true_dv = np.empty((n, 3)), np.empty((n, 3))
        meas_dth, meas_dv = np.empty((n, 3)), np.empty((n, 3))
        c_rn, state = np.empty((n, 3, 3)), np.empty((8, n))  # state: a row per quantity
        _world_loop.run_world(k0, n, self.rate_hz, self._quad, seg_i, seg_o, self._base,
                              self._sensor, z, _world_loop.Outputs(
                                  true_dth, true_dv, meas_dth, meas_dv, c_rn, state),
                              self._work)
        with self._lock:
            self._k = k0 + n
            keep_s = min(t1, self.command_time_s)  # a status still reads at the horizon
            clock = self.host_clock
            kept: tuple[int | None, ...] = () if clock is None else (clock.line_pin(),
                                                                     clock.history_slot())
            for slot in kept:
                if slot is not None:  # or at a pinned line's slot, or one to be pinned
                    keep_s = min(keep_s, slot / self.rate_hz)
            for axis in self.axes.values():
                axis.prune(keep_s)
        return SimSamples(np.arange(k0, k0 + n, dtype=np.int64), meas_dth, meas_dv, true_dth,
                          true_dv, c_rn, state[0], state[1], np.ascontiguousarray(state[2:5].T),
                          state[5], state[6], state[7], self.rate_hz)

    def _kernel_segments(self, axis: Axis, t0: float, t1: float) -> np.ndarray:
        """The axis segments over [t0, t1] plus the start angle reduced mod 360 deg (so the
        kernel's trig keeps full precision after many turns)."""
        seg = self.axes[axis].segments(t0, t1)
        out = np.empty((seg.shape[0], 5))
        out[:, :4] = seg
        np.mod(seg[:, 1], 360.0, out=out[:, 4])
        return out

    def truth_at(self, t_s: float) -> Truth:
        """The true state at t_s (within the stored motion history)."""
        with self._lock:
            seg_i = self._kernel_segments(Axis.INNER, t_s, t_s)
            seg_o = self._kernel_segments(Axis.OUTER, t_s, t_s)
            _, _, c_rn, st = _world_loop.eval_at(float(t_s), seg_i, seg_o, self._base)
        c_rb = gimbal_dcm(st[0] * DEG, st[1] * DEG)
        return Truth(float(t_s), c_rn, c_rn @ c_rb.T, float(st[0]), float(st[1]),
                     st[2:5].copy(), float(st[5]), float(st[6]), float(st[7]))

    def truth_now(self) -> Truth:
        with self._lock:
            return self.truth_at(self.time_s)

    def rates_at(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """True (w_ir^r rad/s, f^r m/s^2) at t_s: the integrands of the increments."""
        with self._lock:
            seg_i = self._kernel_segments(Axis.INNER, t_s, t_s)
            seg_o = self._kernel_segments(Axis.OUTER, t_s, t_s)
            w, f, _, _ = _world_loop.eval_at(float(t_s), seg_i, seg_o, self._base)
        return w, f

    # ----- table commands (at command_time_s) -----------------------------------------
    def _axis(self, axis: int) -> SimAxis:
        try:
            return self.axes[Axis(int(axis))]
        except ValueError:
            raise ValueError(f"axis {axis!r} is unknown, expected 1 (inner) or 2 (outer)") \
                from None

    def move_to(self, axis: int, position_deg: float) -> float:
        """Absolute move; returns its end time (s)."""
        with self._lock:
            return self._axis(axis).move_to(self._check_not_behind(axis), float(position_deg))

    def move_by(self, axis: int, delta_deg: float) -> float:
        with self._lock:
            return self._axis(axis).move_by(self._check_not_behind(axis), float(delta_deg))

    def set_rate(self, axis: int, rate_deg_s: float, *, select_mode: bool = False) -> float:
        """Rate demand (needs Rate mode unless ``select_mode``)."""
        with self._lock:
            ax = self._axis(axis)
            t = self._check_not_behind(axis)
            if select_mode and ax.mode != "Rate":
                ax.set_mode(t, "Rate")
            return ax.set_rate(t, float(rate_deg_s))

    def set_mode(self, axis: int, mode: str) -> None:
        with self._lock:
            self._axis(axis).set_mode(self.halt_time_s(axis), mode)

    def set_interlock(self, axis: int, closed: bool) -> None:
        with self._lock:
            self._axis(axis).set_interlock(self.halt_time_s(axis), closed)

    def stop(self, axis: int) -> float:
        with self._lock:
            return self._axis(axis).stop(self.halt_time_s(axis))

    def estop(self) -> None:
        """Both axes: immediate stop, interlocks open."""
        with self._lock:
            for axis, ax in self.axes.items():
                ax.estop(self.halt_time_s(axis))

    def enable(self, axis: int) -> None:
        with self._lock:
            self._axis(axis).enable(self.command_time_s)

    def set_limits(self, axis: int, max_rate_deg_s: float, max_accel_deg_s2: float) -> None:
        with self._lock:
            self._axis(axis).set_limits(float(max_rate_deg_s), float(max_accel_deg_s2))

    def limits(self, axis: int) -> AxisLimits:
        with self._lock:
            return self._axis(axis).limits()

    def inject_fault(self, axis: int, code: int, ramp: bool = False) -> None:
        with self._lock:
            self._axis(axis).inject_fault(self.halt_time_s(axis), code, ramp)

    def clear_fault(self, axis: int) -> None:
        with self._lock:
            self._axis(axis).clear_fault()

    def axis_status(self, axis: int) -> AxisStatus:
        with self._lock:
            return self._axis(axis).status(self.command_time_s)

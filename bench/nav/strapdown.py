"""Strapdown navigation, forward and reverse, over arrays of IMU increments.

The loop is compiled (``bench/nav/_loop.py``); this module validates inputs, converts
between the public types and the kernel's flat state, and records a decimated
trajectory. Frames and signs follow ``shared/spec/conventions.md``: C_r^n maps IMU
(r) vectors to North-Up-East, velocity is (vn, vu, ve) m/s.

Reverse navigation (method.md, "The flow", step 2): give the samples in forward time
order and the state at the *end*; they are processed last to first with the gyro
increments and Earth rate negated and the velocity negated inside the loop. The
returned state is the one at the start, with velocity in its normal sign.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np

from bench.nav.attitude import dcm_to_quat, quat_to_dcm


@dataclass
class NavState:
    """Navigation state: attitude C_r^n, velocity N-U-E, geodetic position."""

    c_rn: np.ndarray
    vel_n: np.ndarray
    lat_rad: float
    lon_rad: float
    height_m: float

    def __post_init__(self) -> None:
        self.c_rn = np.asarray(self.c_rn, dtype=float).reshape(3, 3)
        self.vel_n = np.asarray(self.vel_n, dtype=float).reshape(3)
        self.lat_rad = float(self.lat_rad)
        self.lon_rad = float(self.lon_rad)
        self.height_m = float(self.height_m)

    @classmethod
    def at_rest(cls, c_rn: np.ndarray, lat_rad: float, lon_rad: float = 0.0,
                height_m: float = 0.0) -> NavState:
        """A state with zero velocity."""
        return cls(c_rn, np.zeros(3), lat_rad, lon_rad, height_m)

    def copy(self) -> NavState:
        return NavState(self.c_rn.copy(), self.vel_n.copy(), self.lat_rad, self.lon_rad,
                        self.height_m)


@dataclass
class Trajectory:
    """Recorded states, in increasing time order.

    ``index[i]`` is the sample boundary the row belongs to: time ``index / rate_hz`` from
    the start of the arrays given to :func:`navigate` (0 = before the first sample).
    """

    index: np.ndarray      # (m,) int64
    q_rn: np.ndarray       # (m, 4) scalar-first quaternion of C_r^n
    vel_n: np.ndarray      # (m, 3) m/s, N-U-E
    lat_rad: np.ndarray    # (m,)
    lon_rad: np.ndarray    # (m,)
    height_m: np.ndarray   # (m,)
    rate_hz: float

    @property
    def time_s(self) -> np.ndarray:
        return self.index / self.rate_hz

    def __len__(self) -> int:
        return int(self.index.shape[0])

    def c_rn(self, i: int) -> np.ndarray:
        """C_r^n of row i."""
        return quat_to_dcm(self.q_rn[i])

    def state(self, i: int) -> NavState:
        """Row i as a NavState."""
        return NavState(self.c_rn(i), self.vel_n[i].copy(), self.lat_rad[i],
                        self.lon_rad[i], self.height_m[i])


def _check_increments(name: str, a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{name} must be an (n, 3) array, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite (found NaN or inf)")
    return a


def _check_state(state: NavState) -> None:
    lat_deg = math.degrees(state.lat_rad)
    if not (math.isfinite(lat_deg) and -90.0 <= lat_deg <= 90.0):
        raise ValueError(f"latitude {lat_deg!r} deg is outside the range [-90, 90] deg")
    for name, value in (("lon_rad", state.lon_rad), ("height_m", state.height_m)):
        if not math.isfinite(value):
            raise ValueError(f"{name}={value!r} must be finite")
    if not np.all(np.isfinite(state.vel_n)):
        raise ValueError("vel_n must be finite")
    c = state.c_rn
    if not np.all(np.isfinite(c)) or np.max(np.abs(c @ c.T - np.eye(3))) > 1e-6:
        raise ValueError("c_rn must be a rotation matrix (C C^T = I within 1e-6)")


def state_vector(state: NavState) -> np.ndarray:
    """The kernel's flat state (q_rn, vel_n, lat, lon, h)."""
    s = np.empty(10)
    s[0:4] = dcm_to_quat(state.c_rn)
    s[4:7] = state.vel_n
    s[7], s[8], s[9] = state.lat_rad, state.lon_rad, state.height_m
    return s


def navigate(state: NavState, dtheta_rad: np.ndarray, dv_mps: np.ndarray, rate_hz: float,
             *, reverse: bool = False, hold_height: bool = True, coning: bool = True,
             sculling: bool = True, record_every: int = 1) -> tuple[NavState, Trajectory]:
    """Strapdown over the increments; returns the final state and the recorded trajectory.

    Forward: ``state`` is at the start of the first sample, the result at the end of
    the last. Reverse: ``state`` is at the end of the last sample, the result at the
    start of the first. ``hold_height`` keeps the height fixed and vertical velocity 0.
    """
    if not (isinstance(rate_hz, numbers.Real) and math.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"rate_hz={rate_hz!r} must be a finite number > 0 Hz")
    if not (isinstance(record_every, (int, np.integer)) and record_every >= 1):
        raise ValueError(f"record_every={record_every!r} must be an integer >= 1")
    _check_state(state)
    dtheta = _check_increments("dtheta_rad", dtheta_rad)
    dv = _check_increments("dv_mps", dv_mps)
    if dtheta.shape != dv.shape:
        raise ValueError(f"dtheta_rad {dtheta.shape} and dv_mps {dv.shape} differ in shape")
    n = dtheta.shape[0]
    record_every = int(record_every)
    rows = 1 + (-(-n // record_every) if reverse else n // record_every + (n % record_every > 0))
    out_s = np.empty((rows, 10))
    out_index = np.empty(rows, dtype=np.int64)
    s = state_vector(state)
    if reverse:
        s[4:7] = -s[4:7]
    from bench.nav import _loop  # compiled: numba loads on first use, not on import

    m = _loop.nav_loop(s, dtheta, dv, 1.0 / float(rate_hz), bool(reverse), bool(hold_height),
                       bool(coning), bool(sculling), record_every, out_index, out_s)
    out_s, out_index = out_s[:m], out_index[:m]
    if reverse:
        s[4:7] = -s[4:7]
        out_s = out_s[::-1].copy()
        out_index = out_index[::-1].copy()
        out_s[:, 4:7] = -out_s[:, 4:7]
    final = NavState(quat_to_dcm(s[0:4]), s[4:7].copy(), s[7], s[8], s[9])
    traj = Trajectory(out_index, out_s[:, 0:4], out_s[:, 4:7], out_s[:, 7], out_s[:, 8],
                      out_s[:, 9], float(rate_hz))
    return final, traj

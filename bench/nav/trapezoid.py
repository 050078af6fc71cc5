"""Trapezoidal (or triangular) rest-to-rest move profiles at rate and acceleration limits.

The one home of the move shape: its duration, the cruise rate that gives a wanted
duration, and the angle and rate along it (vectorised over times and moves), used by
``bench.path.Path``, the paths of the procedures and the tests.
"""

from __future__ import annotations

import math

import numpy as np


def move_duration_s(distance_deg: float, max_rate_deg_s: float, max_accel_deg_s2: float) -> float:
    """Time of a rest-to-rest move of |distance| at the limits."""
    d = abs(distance_deg)
    if d == 0.0:
        return 0.0
    if max_rate_deg_s <= 0 or max_accel_deg_s2 <= 0:
        raise ValueError("max_rate_deg_s and max_accel_deg_s2 must be positive, "
                         f"got {max_rate_deg_s}, {max_accel_deg_s2}")
    d_ramp = max_rate_deg_s**2 / max_accel_deg_s2  # distance of accel + decel ramps
    if d >= d_ramp:
        return d / max_rate_deg_s + max_rate_deg_s / max_accel_deg_s2
    return 2.0 * math.sqrt(d / max_accel_deg_s2)


def min_duration_s(distance_deg: float, max_accel_deg_s2: float) -> float:
    """The shortest rest-to-rest move of |distance| at the acceleration (triangular);
    infinite for a non-positive acceleration."""
    if not max_accel_deg_s2 > 0:
        return math.inf
    return 2.0 * math.sqrt(abs(distance_deg) / max_accel_deg_s2)


def cruise_rate_deg_s(distance_deg: float, duration_s: float, max_accel_deg_s2: float) -> float:
    """Cruise rate at which a rest-to-rest move of |distance| lasts exactly ``duration_s``.

    Solves d/r + r/a = T for the smaller root r. ValueError when the move cannot fit
    (T shorter than ``min_duration_s``, or a non-positive T or a); callers word the
    error for their own settings.
    """
    a, d, t = float(max_accel_deg_s2), abs(float(distance_deg)), float(duration_s)
    disc = (a * t) ** 2 - 4.0 * a * d
    if not (t > 0 and a > 0) or disc < 0:
        raise ValueError(f"a {d:g} deg move cannot last {t:g} s at {a:g} deg/s^2")
    return 0.5 * (a * t - math.sqrt(disc))


ArrayLike = np.ndarray | float


def profile(tau_s: ArrayLike, distance_deg: ArrayLike, max_rate_deg_s: ArrayLike,
            max_accel_deg_s2: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """(angle_deg, rate_deg_s) at ``tau_s`` after the start of rest-to-rest moves.

    All arguments broadcast against each other, so one call evaluates many times of one
    move or one time of many moves; before the start the move is at 0, after its end
    at ``distance_deg``.
    """
    dist = np.asarray(distance_deg, dtype=float)
    d, a = np.abs(dist), np.asarray(max_accel_deg_s2, dtype=float)
    vmax = np.asarray(max_rate_deg_s, dtype=float)
    v_peak = np.minimum(vmax, np.sqrt(d * a))
    t_ramp = np.where(d > 0, v_peak / np.where(a > 0, a, 1.0), 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        total = np.where(d >= vmax ** 2 / a, d / vmax + vmax / a, 2.0 * np.sqrt(d / a))
    total = np.where(d > 0, total, 0.0)
    tau = np.clip(np.asarray(tau_s, dtype=float), 0.0, total)
    t_end = np.clip(total - tau, 0.0, None)
    cruise_end = total - t_ramp
    along = np.where(tau < t_ramp, 0.5 * a * tau ** 2,
                     np.where(tau < cruise_end, 0.5 * a * t_ramp ** 2 + v_peak * (tau - t_ramp),
                              d - 0.5 * a * t_end ** 2))
    speed = np.where(tau < t_ramp, a * tau, np.where(tau < cruise_end, v_peak, a * t_end))
    sign = np.where(dist < 0, -1.0, 1.0)
    return sign * along, sign * speed


def move_profile(t_s: np.ndarray, distance_deg: float, max_rate_deg_s: float,
                 max_accel_deg_s2: float) -> tuple[np.ndarray, np.ndarray]:
    """(angle_deg, rate_deg_s) at times t after the start of one rest-to-rest move."""
    return profile(t_s, distance_deg, max_rate_deg_s, max_accel_deg_s2)

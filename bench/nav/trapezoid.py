"""Trapezoidal (or triangular) rest-to-rest move profiles at rate and acceleration limits."""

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


def move_profile(t_s: np.ndarray, distance_deg: float, max_rate_deg_s: float,
                 max_accel_deg_s2: float) -> tuple[np.ndarray, np.ndarray]:
    """(angle_deg, rate_deg_s) at times t after the start of a rest-to-rest move."""
    t = np.clip(np.asarray(t_s, dtype=float), 0.0, None)
    sign = 1.0 if distance_deg >= 0 else -1.0
    d = abs(distance_deg)
    a = max_accel_deg_s2
    total = move_duration_s(d, max_rate_deg_s, a)
    v_peak = min(max_rate_deg_s, math.sqrt(d * a)) if d > 0 else 0.0
    t_ramp = v_peak / a if d > 0 else 0.0
    t_cruise = total - 2.0 * t_ramp
    angle = np.where(
        t < t_ramp, 0.5 * a * t**2,
        np.where(t < t_ramp + t_cruise, 0.5 * a * t_ramp**2 + v_peak * (t - t_ramp),
                 d - 0.5 * a * np.clip(total - t, 0.0, None) ** 2))
    rate = np.where(t < t_ramp, a * t,
                    np.where(t < t_ramp + t_cruise, v_peak, a * np.clip(total - t, 0.0, None)))
    return sign * angle, sign * rate

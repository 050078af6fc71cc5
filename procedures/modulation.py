"""16-position dual-axis rotation modulation (method.md), as a checkable Path.

Each step is a 180 deg turn about the azimuth (A, inner, about r's y) axis or the outer
(O, about b's x) axis; + and - are the directions. Steps 1-8 are common; steps 9-16 are
the improved scheme (default) or the classic one. A position is held for ``dwell_s``
before every turn, so a cycle is 16 x (dwell_s + turn_s) and ends where it began.

Directions are the sensor's (decision): "O-" is a negative turn about the IMU's own x
axis. The outer axis is fixed to the base (b's x) while the inner axis carries the IMU,
so with the inner angle at 180 deg the IMU's x axis points along -x_b and "O-" is a
positive outer-motor turn. Read as motor directions instead, the two O- turns of steps
1-4 would add (-360 deg about the base-fixed x_b) and the outer scale-factor effect
would only cancel over the whole cycle; read as sensor directions, a diagonal
scale-factor error (which leaves an attitude error of dK times the signed turn, along
the turn axis in space) cancels every 4 steps on both axes, as the scheme intends.
``scale_factor_residual`` computes that closed form; the tests check it by quadrature.
"""

from __future__ import annotations

import math

import numpy as np

from bench.errors import ConfigError
from bench.nav import trapezoid
from bench.nav.attitude import DEG, gimbal_dcm
from bench.path import Path, Step
from drivers.table.base import Axis

COMMON = ("A+", "O-", "A+", "O-", "O-", "A+", "O-", "A+")
SCHEMES: dict[str, tuple[str, ...]] = {
    "improved": COMMON + ("O+", "A-", "O+", "A-", "A-", "O+", "A-", "O+"),
    "classic": COMMON + ("A-", "O+", "A-", "O+", "O+", "A-", "O+", "A-"),
}
TURN_DEG = 180.0
DEFAULT_TURN_S = 10.0
DEFAULT_DWELL_S = 80.0
DEFAULT_ACCEL_DEG_S2 = 20.0


def sequence(scheme: str) -> tuple[str, ...]:
    """The 16 steps of a scheme, e.g. ('A+', 'O-', ...)."""
    try:
        return SCHEMES[scheme]
    except KeyError:
        raise ConfigError(f"nav.scheme={scheme!r} is not a modulation scheme, expected one "
                          f"of {sorted(SCHEMES)}") from None


def turn_rate_deg_s(turn_s: float, accel_deg_s2: float) -> float:
    """Cruise rate that makes a rest-to-rest 180 deg turn last ``turn_s`` at ``accel``.

    Solves 180/r + r/a = T for the smaller root r; needs a T^2 >= 4 * 180.
    """
    try:
        return trapezoid.cruise_rate_deg_s(TURN_DEG, turn_s, accel_deg_s2)
    except ValueError:
        t_min = trapezoid.min_duration_s(TURN_DEG, float(accel_deg_s2))
        raise ConfigError(f"turn_s={turn_s:g} s is too short for a 180 deg turn at "
                          f"{accel_deg_s2:g} deg/s^2: expected >= {t_min:.3g} s") from None


def step_axes(scheme: str, start_inner_deg: float = 0.0) -> list[tuple[Axis, float]]:
    """(axis, signed motor turn in deg) for each of the 16 steps.

    The inner angle must be a multiple of 180 deg whenever an outer turn starts, so the
    IMU's x axis lies along +-x_b; the sign of the motor turn follows it.
    """
    inner = float(start_inner_deg)
    if abs(math.remainder(inner, TURN_DEG)) > 1e-9:
        raise ConfigError(f"modulation start inner angle {inner:g} deg: expected a "
                          "multiple of 180 deg")
    out = []
    for code in sequence(scheme):
        sign = 1.0 if code[1] == "+" else -1.0
        if code[0] == "A":
            out.append((Axis.INNER, sign * TURN_DEG))
            inner += sign * TURN_DEG
        else:
            x_along_xb = 1.0 if round(inner / TURN_DEG) % 2 == 0 else -1.0
            out.append((Axis.OUTER, sign * x_along_xb * TURN_DEG))
    return out


def dwell_angles_deg(scheme: str, start_deg: tuple[float, float] = (0.0, 0.0)
                     ) -> np.ndarray:
    """(16, 2) (inner, outer) angles of the 16 dwells, each after its turn."""
    inner, outer = start_deg
    out = []
    for axis, d in step_axes(scheme, inner):
        if axis is Axis.INNER:
            inner += d
        else:
            outer += d
        out.append((inner, outer))
    return np.array(out)


def modulation_path(scheme: str = "improved", *, duration_s: float,
                    turn_s: float = DEFAULT_TURN_S, dwell_s: float = DEFAULT_DWELL_S,
                    accel_deg_s2: float = DEFAULT_ACCEL_DEG_S2, start_s: float = 0.0,
                    start_inner_deg: float = 0.0, name: str | None = None) -> Path:
    """Repeat the 16-position cycle from ``start_s`` to ``start_s + duration_s``.

    Each position is held ``dwell_s`` before its turn; only whole steps that end within
    the duration are commanded, so the motion ends at rest inside the path.
    """
    if dwell_s < 0:
        raise ConfigError(f"dwell_s={dwell_s:g} s must be >= 0")
    if duration_s <= 0:
        raise ConfigError(f"nav.duration_s={duration_s:g} s must be > 0")
    rate = turn_rate_deg_s(turn_s, accel_deg_s2)
    steps_def = step_axes(scheme, start_inner_deg)
    period = dwell_s + turn_s
    steps: list[Step] = []
    k = 0
    while (k + 1) * period <= duration_s + 1e-9:
        axis, d = steps_def[k % 16]
        steps.append(Step(start_s + k * period + dwell_s, axis, "move_by", d, rate,
                          accel_deg_s2))
        k += 1
    phases = [(start_s, start_s + duration_s, f"16-position modulation ({scheme})")]
    return Path(name or f"modulation-{scheme}", start_s + duration_s, steps, phases)


def mean_dwell_dcm(scheme: str, start_deg: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """Mean of C_r^b over the 16 dwells (zero for a balanced scheme)."""
    angles = dwell_angles_deg(scheme, start_deg) * DEG
    return np.mean([gimbal_dcm(i, o) for i, o in angles], axis=0)


def scale_factor_residual(scheme: str, gyro_sf_ppm: np.ndarray, n_steps: int,
                          start_deg: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """Attitude error in b (rad) left by gyro scale-factor errors after ``n_steps`` turns.

    The exact integral of C_r^b dK_G w_br^r dt over each turn (static base): during an
    inner turn w_br^r = y * theta_dot, during an outer turn w_br^r = R_y(theta)^T x *
    phi_dot. The integrand is constant during an inner turn (C_r^b y = R_x(outer) y and
    dK y = dKy y) and during an outer turn (inner at k pi makes R_y dK R_y^T = dK and
    R_x(phi) x = x), so each turn contributes a closed-form term.
    """
    dk = np.diag(np.asarray(gyro_sf_ppm, float) * 1e-6)
    inner, outer = start_deg[0] * DEG, start_deg[1] * DEG
    total = np.zeros(3)
    x, y = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    for k in range(n_steps):
        axis, d = step_axes(scheme, start_deg[0])[k % 16]
        d_rad = d * DEG
        if axis is Axis.INNER:
            # C_r^b(t) dK y: C_r^b y = R_x(outer) y does not depend on the inner angle,
            # and dK y = dKy y, so the integrand is constant.
            total += gimbal_dcm(inner, outer) @ dk @ y * d_rad
            inner += d_rad
        else:
            # w^r = R_y(inner)^T x phi_dot; C_r^b dK R_y^T x with R_y(k pi) diagonal:
            # R_y dK R_y^T = dK, so the integrand is R_x(phi) dK x = dKx x.
            ry = gimbal_dcm(inner, 0.0)
            total += gimbal_dcm(0.0, outer) @ ry @ dk @ ry.T @ x * d_rad
            outer += d_rad
    return total

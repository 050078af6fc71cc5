"""WGS-84 Earth: rate, radii, normal gravity, in the N-U-E navigation frame.

Vectors in the navigation frame are ordered (north, up, east), see
``shared/spec/conventions.md``.
"""

from __future__ import annotations

import math

import numpy as np

EARTH_RATE_RAD_S = 7.292115e-5
SEMI_MAJOR_M = 6378137.0
FLATTENING = 1.0 / 298.257223563
ECC2 = FLATTENING * (2.0 - FLATTENING)
G0_MPS2 = 9.80665  # standard gravity: the unit of "g" and of ug
UG_MPS2 = 9.80665e-6

# Somigliana normal gravity, WGS-84 constants
_GAMMA_E = 9.7803253359
_K_SOMIGLIANA = 0.00193185265241
_M_RATIO = 0.00344978650684  # omega^2 a^2 b / GM


def check_latitude(latitude_deg: float) -> None:
    """Raise ValueError naming the parameter if latitude is outside [-90, 90] deg."""
    if not (-90.0 <= float(latitude_deg) <= 90.0) or not math.isfinite(float(latitude_deg)):
        raise ValueError(f"latitude_deg={latitude_deg!r} is outside the range [-90, 90] deg")


def radii(lat_rad: float) -> tuple[float, float]:
    """Meridian and transverse (prime vertical) radii of curvature, m."""
    s2 = math.sin(lat_rad) ** 2
    w = math.sqrt(1.0 - ECC2 * s2)
    r_meridian = SEMI_MAJOR_M * (1.0 - ECC2) / w**3
    r_transverse = SEMI_MAJOR_M / w
    return r_meridian, r_transverse


def gravity_s2(sin2_lat: float, height_m: float) -> float:
    """WGS-84 normal gravity (gravitation plus centrifugal), m/s^2, from sin^2(latitude)
    and height: the one formula, compiled as it stands into the numba kernels
    (``bench.nav._loop.gravity_s2``)."""
    g_surface = _GAMMA_E * (1.0 + _K_SOMIGLIANA * sin2_lat) / math.sqrt(1.0 - ECC2 * sin2_lat)
    h = height_m / SEMI_MAJOR_M
    return g_surface * (1.0 - 2.0 * h * (1.0 + FLATTENING + _M_RATIO - 2.0 * FLATTENING * sin2_lat)
                        + 3.0 * h * h)


def gravity(lat_rad: float, height_m: float) -> float:
    """WGS-84 normal gravity magnitude (gravitation plus centrifugal), m/s^2."""
    return gravity_s2(math.sin(lat_rad) ** 2, height_m)


def gravity_n(lat_rad: float, height_m: float) -> np.ndarray:
    """Normal gravity vector in N-U-E (points down: negative up component)."""
    return np.array([0.0, -gravity(lat_rad, height_m), 0.0])


def earth_rate_n(lat_rad: float) -> np.ndarray:
    """Earth rate w_ie^n in N-U-E, rad/s."""
    return EARTH_RATE_RAD_S * np.array([math.cos(lat_rad), math.sin(lat_rad), 0.0])


def transport_rate_n(vel_n: np.ndarray, lat_rad: float, height_m: float) -> np.ndarray:
    """Transport rate w_en^n in N-U-E for velocity (vn, vu, ve), rad/s."""
    rm, rn = radii(lat_rad)
    vn, _, ve = vel_n
    return np.array([ve / (rn + height_m),
                     ve * math.tan(lat_rad) / (rn + height_m),
                     -vn / (rm + height_m)])

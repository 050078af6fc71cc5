"""Compiled (numba) strapdown kernels: per-sample update and the loop over samples.

State vector ``s`` (10,): quaternion q_rn scalar-first (0-3), velocity N-U-E m/s (4-6),
latitude rad (7), longitude rad (8), height m (9). q_rn maps r-frame vectors to n.

Per sample k (increments dtheta_k, dv_k over dt, previous sample's dtheta_{k-1}, dv_{k-1}):
- attitude: q <- exp(-w_in dt) * q * exp(phi_k), phi_k = dtheta_k + dtheta_{k-1} x dtheta_k / 12
  (two-sample coning), exponentials exact (rotation vector -> quaternion);
- velocity: dv_r = dv_k + dtheta_k x dv_k / 2 (rotation)
  + (dtheta_{k-1} x dv_k + dv_{k-1} x dtheta_k) / 12 (sculling);
  v <- v + (I - [w_in dt x] / 2) C_rn dv_r + (g^n - (2 w_ie + w_en) x v) dt;
- position from the mean of old and new velocity; optional height hold (vu = 0, h fixed).

``earth_sign = -1`` negates Earth rate for reverse navigation. All functions are
``@njit(cache=True)`` so other compiled loops (filters) can call them.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from bench.nav import earth
from bench.nav.earth import EARTH_RATE_RAD_S, ECC2, SEMI_MAJOR_M

__all__ = ["EARTH_RATE_RAD_S", "ECC2", "SEMI_MAJOR_M", "gravity_nb", "gravity_s2", "nav_loop",
           "nav_step", "radii_nb"]

# earth.gravity_s2's formula, compiled (its constants are frozen in at compile time)
gravity_s2 = njit(cache=True, inline="always")(earth.gravity_s2)


@njit(cache=True, nogil=True, inline="always")
def put_row(out: np.ndarray, m: int, src: np.ndarray) -> None:
    """``out[m, :] = src``, element by element: numba's array-into-slice assignment
    brings in its shape-mismatch message (about 2 s of compile per process), which a
    row copy of known length never needs."""
    for j in range(out.shape[1]):
        out[m, j] = src[j]


@njit(cache=True, nogil=True)
def gravity_nb(lat_rad: float, height_m: float) -> float:
    """WGS-84 normal gravity magnitude, m/s^2 (earth.gravity, compiled)."""
    return gravity_s2(math.sin(lat_rad) ** 2, height_m)


@njit(cache=True, nogil=True)
def radii_nb(lat_rad: float) -> tuple[float, float]:
    """Meridian and transverse radii of curvature, m (as earth.radii)."""
    s2 = math.sin(lat_rad) ** 2
    w = math.sqrt(1.0 - ECC2 * s2)
    return SEMI_MAJOR_M * (1.0 - ECC2) / (w * w * w), SEMI_MAJOR_M / w


@njit(cache=True, nogil=True)
def rotvec_quat(x: float, y: float, z: float) -> tuple[float, float, float, float]:
    """Exact quaternion of the rotation vector (x, y, z), scalar first."""
    a2 = x * x + y * y + z * z
    if a2 < 1e-16:
        c = 1.0 - a2 / 8.0
        s = 0.5 - a2 / 48.0
    else:
        a = math.sqrt(a2)
        c = math.cos(0.5 * a)
        s = math.sin(0.5 * a) / a
    return c, s * x, s * y, s * z


@njit(cache=True, nogil=True)
def qmul(p0: float, p1: float, p2: float, p3: float,
         q0: float, q1: float, q2: float, q3: float) -> tuple[float, float, float, float]:
    """Hamilton product p * q (q applied first)."""
    return (p0 * q0 - p1 * q1 - p2 * q2 - p3 * q3,
            p0 * q1 + p1 * q0 + p2 * q3 - p3 * q2,
            p0 * q2 - p1 * q3 + p2 * q0 + p3 * q1,
            p0 * q3 + p1 * q2 - p2 * q1 + p3 * q0)


@njit(cache=True, nogil=True)
def correct_attitude(s: np.ndarray, px: float, py: float, pz: float) -> None:
    """A filter's attitude feedback, C_true = (I + [phi x]) C_est: the quaternion s[0:4]
    turned by the small angle phi = (px, py, pz) rad of the n frame."""
    hh = math.sqrt(px * px + py * py + pz * pz)
    c = math.cos(0.5 * hh)
    sn = 0.5 if hh < 1e-12 else math.sin(0.5 * hh) / hh
    s[0], s[1], s[2], s[3] = qmul(c, sn * px, sn * py, sn * pz, s[0], s[1], s[2], s[3])


@njit(cache=True, nogil=True)
def nav_step(s: np.ndarray, gx: float, gy: float, gz: float, ax: float, ay: float,
             az: float, pgx: float, pgy: float, pgz: float, pax: float, pay: float,
             paz: float, dt: float, earth_sign: float, hold_height: bool,
             coning: bool, sculling: bool) -> None:
    """Advance state ``s`` in place by one sample (g*: dtheta, a*: dv, p*: previous sample)."""
    q0, q1, q2, q3 = s[0], s[1], s[2], s[3]
    vn, vu, ve = s[4], s[5], s[6]
    lat, h = s[7], s[9]

    sl = math.sin(lat)
    cl = math.cos(lat)
    w = math.sqrt(1.0 - ECC2 * sl * sl)
    rn = SEMI_MAJOR_M / w + h
    rm = SEMI_MAJOR_M * (1.0 - ECC2) / (w * w * w) + h
    wie_n = earth_sign * EARTH_RATE_RAD_S * cl
    wie_u = earth_sign * EARTH_RATE_RAD_S * sl
    wen_n = ve / rn
    wen_u = ve * sl / (cl * rn)
    wen_e = -vn / rm
    win_n = wie_n + wen_n
    win_u = wie_u + wen_u
    win_e = wen_e
    g = gravity_nb(lat, h)

    # velocity increment in r (rotation + sculling)
    rx = ax + 0.5 * (gy * az - gz * ay)
    ry = ay + 0.5 * (gz * ax - gx * az)
    rz = az + 0.5 * (gx * ay - gy * ax)
    if sculling:
        rx += ((pgy * az - pgz * ay) + (pay * gz - paz * gy)) / 12.0
        ry += ((pgz * ax - pgx * az) + (paz * gx - pax * gz)) / 12.0
        rz += ((pgx * ay - pgy * ax) + (pax * gy - pay * gx)) / 12.0
    # C_rn from q
    c00 = q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3
    c01 = 2.0 * (q1 * q2 - q0 * q3)
    c02 = 2.0 * (q1 * q3 + q0 * q2)
    c10 = 2.0 * (q1 * q2 + q0 * q3)
    c11 = q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3
    c12 = 2.0 * (q2 * q3 - q0 * q1)
    c20 = 2.0 * (q1 * q3 - q0 * q2)
    c21 = 2.0 * (q2 * q3 + q0 * q1)
    c22 = q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3
    un = c00 * rx + c01 * ry + c02 * rz
    uu = c10 * rx + c11 * ry + c12 * rz
    ue = c20 * rx + c21 * ry + c22 * rz
    zn, zu, ze = win_n * dt, win_u * dt, win_e * dt
    dn = un - 0.5 * (zu * ue - ze * uu)
    du = uu - 0.5 * (ze * un - zn * ue)
    de = ue - 0.5 * (zn * uu - zu * un)
    # Coriolis + transport: -(2 w_ie + w_en) x v; gravity points down (-up)
    an, au, ae = 2.0 * wie_n + wen_n, 2.0 * wie_u + wen_u, wen_e
    vn1 = vn + dn - (au * ve - ae * vu) * dt
    vu1 = vu + du - (ae * vn - an * ve) * dt - g * dt
    ve1 = ve + de - (an * vu - au * vn) * dt

    # attitude
    phx, phy, phz = gx, gy, gz
    if coning:
        phx += (pgy * gz - pgz * gy) / 12.0
        phy += (pgz * gx - pgx * gz) / 12.0
        phz += (pgx * gy - pgy * gx) / 12.0
    b0, b1, b2, b3 = rotvec_quat(phx, phy, phz)
    n0, n1, n2, n3 = rotvec_quat(-zn, -zu, -ze)
    t0, t1, t2, t3 = qmul(q0, q1, q2, q3, b0, b1, b2, b3)
    t0, t1, t2, t3 = qmul(n0, n1, n2, n3, t0, t1, t2, t3)
    norm = 1.0 / math.sqrt(t0 * t0 + t1 * t1 + t2 * t2 + t3 * t3)
    s[0], s[1], s[2], s[3] = t0 * norm, t1 * norm, t2 * norm, t3 * norm

    # position
    if hold_height:
        vu1 = 0.0
    mn, mu, me = 0.5 * (vn + vn1), 0.5 * (vu + vu1), 0.5 * (ve + ve1)
    s[7] = lat + mn / rm * dt
    s[8] = s[8] + me / (rn * cl) * dt
    if not hold_height:
        s[9] = h + mu * dt
    s[4], s[5], s[6] = vn1, vu1, ve1


@njit(cache=True, nogil=True)
def nav_loop(s: np.ndarray, dtheta: np.ndarray, dv: np.ndarray, dt: float,
             reverse: bool, hold_height: bool, coning: bool, sculling: bool,
             record_every: int, out_index: np.ndarray, out_s: np.ndarray) -> int:
    """Run all samples; record ``s`` every ``record_every`` samples. Returns rows written.

    Forward: samples 0..n-1 in order; the state after sample k has index k+1 (the last
    sample is always recorded).
    Reverse: samples n-1..0, gyro increments and Earth rate negated (the caller negates the
    velocity); the state after sample k has index k. The starting state is row 0.
    """
    n = dtheta.shape[0]
    m = 0
    put_row(out_s, m, s)
    out_index[m] = 0 if not reverse else n
    m += 1
    pgx = pgy = pgz = pax = pay = paz = 0.0
    if not reverse:
        for k in range(n):
            gx, gy, gz = dtheta[k, 0], dtheta[k, 1], dtheta[k, 2]
            ax, ay, az = dv[k, 0], dv[k, 1], dv[k, 2]
            nav_step(s, gx, gy, gz, ax, ay, az, pgx, pgy, pgz, pax, pay, paz, dt, 1.0,
                     hold_height, coning, sculling)
            pgx, pgy, pgz, pax, pay, paz = gx, gy, gz, ax, ay, az
            if (k + 1) % record_every == 0 or k == n - 1:
                put_row(out_s, m, s)
                out_index[m] = k + 1
                m += 1
    else:
        for k in range(n - 1, -1, -1):
            gx, gy, gz = -dtheta[k, 0], -dtheta[k, 1], -dtheta[k, 2]
            ax, ay, az = dv[k, 0], dv[k, 1], dv[k, 2]
            nav_step(s, gx, gy, gz, ax, ay, az, pgx, pgy, pgz, pax, pay, paz, dt, -1.0,
                     hold_height, coning, sculling)
            pgx, pgy, pgz, pax, pay, paz = gx, gy, gz, ax, ay, az
            if k % record_every == 0:
                put_row(out_s, m, s)
                out_index[m] = k
                m += 1
    return m

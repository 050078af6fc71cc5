"""Compiled (numba) error-model terms of the alignment chain: the attitude matrix of a
quaternion state, the per-sample integrals a filter step accumulates and the superset
error-model matrix F (30x30, bench/nav/error_model.py) built from them.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from bench.nav._loop import EARTH_RATE_RAD_S, ECC2, SEMI_MAJOR_M, gravity_nb

N_SUPER = 30   # the error model (bench/nav/error_model.py)


@njit(cache=True, nogil=True)
def dcm_rows(s: np.ndarray) -> tuple:
    """C_r^n of the state's quaternion s[0:4], row-major, as nine scalars (no array)."""
    q0, q1, q2, q3 = s[0], s[1], s[2], s[3]
    return (q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3, 2.0 * (q1 * q2 - q0 * q3),
            2.0 * (q1 * q3 + q0 * q2),
            2.0 * (q1 * q2 + q0 * q3), q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3,
            2.0 * (q2 * q3 - q0 * q1),
            2.0 * (q1 * q3 - q0 * q2), 2.0 * (q2 * q3 + q0 * q1),
            q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3)


@njit(cache=True, nogil=True)
def build_f(s: np.ndarray, acc: np.ndarray, t_s: float, earth_sign: float) -> np.ndarray:
    """Superset error-model matrix F (30x30, SI units) averaged over one filter step.

    ``acc`` rows 0-2: sum of C_r^n dt (drift/bias columns 0-2), sum of C_r^n W_g(dtheta)
    (columns 3-11, gyro scale factor then misalignment), sum of C_r^n W_a(dv) (12-17),
    velocity increment in n (column 18); ``t_s`` is the step length.
    """
    f = np.zeros((N_SUPER, N_SUPER))
    lat, h = s[7], s[9]
    vn, ve = s[4], s[6]
    sl, cl = math.sin(lat), math.cos(lat)
    w = math.sqrt(1.0 - ECC2 * sl * sl)
    rn = SEMI_MAJOR_M / w + h
    rm = SEMI_MAJOR_M * (1.0 - ECC2) / (w * w * w) + h
    om = earth_sign * EARTH_RATE_RAD_S
    wie0, wie1, wie2 = om * cl, om * sl, 0.0  # scalars: an array expression is a compile
    wen0, wen1, wen2 = ve / rn, ve * sl / (cl * rn), -vn / rm  # of its own on a first run
    win0, win1, win2 = wie0 + wen0, wie1 + wen1, wie2 + wen2
    # phi rows: -[w_in x] phi + dw_in - C dw
    f[0, 1], f[0, 2] = win2, -win1
    f[1, 0], f[1, 2] = -win2, win0
    f[2, 0], f[2, 1] = win1, -win0
    f[0, 5] = 1.0 / rn
    f[1, 5] = sl / (cl * rn)
    f[2, 3] = -1.0 / rm
    f[0, 6] = -om * sl
    f[1, 6] = om * cl + ve / (rn * cl * cl)
    # dV rows: [f x] phi - [(2 w_ie + w_en) x] dV + C df + dg
    fn0, fn1, fn2 = acc[0, 18] / t_s, acc[1, 18] / t_s, acc[2, 18] / t_s
    f[3, 1], f[3, 2] = -fn2, fn1
    f[4, 0], f[4, 2] = fn2, -fn0
    f[5, 0], f[5, 1] = -fn1, fn0
    a0, a1, a2 = 2.0 * wie0 + wen0, 2.0 * wie1 + wen1, 2.0 * wie2 + wen2
    f[3, 4], f[3, 5] = a2, -a1
    f[4, 3], f[4, 5] = -a2, a0
    f[5, 3], f[5, 4] = a1, -a0
    # gravity g^n = (0, -g, 0): slopes in latitude and height (central differences)
    f[4, 6] = -(gravity_nb(lat + 1e-6, h) - gravity_nb(lat - 1e-6, h)) / 2e-6
    f[4, 7] = -(gravity_nb(lat, h + 1.0) - gravity_nb(lat, h - 1.0)) / 2.0
    # position rows (dLat, dh, dLon)
    f[6, 3] = 1.0 / rm
    f[7, 4] = 1.0
    f[8, 5] = 1.0 / (rn * cl)
    for i in range(3):
        for j in range(3):
            f[i, 12 + j] = -acc[i, j] / t_s        # gyro drift
            f[3 + i, 9 + j] = acc[i, j] / t_s      # accel bias
        for j in range(9):
            f[i, 15 + j] = -acc[i, 3 + j] / t_s    # gyro scale factor, misalignment
        for j in range(6):
            f[3 + i, 24 + j] = acc[i, 12 + j] / t_s  # accel scale factor, misalignment
    return f


@njit(cache=True, nogil=True)
def accumulate_row(acc: np.ndarray, i: int, c0: float, c1: float, c2: float, gx: float,
                   gy: float, gz: float, ax: float, ay: float, az: float, dt: float) -> None:
    """Add one sample's terms of row i of C_r^n (c0, c1, c2) to the filter step's sums."""
    acc[i, 0] += c0 * dt
    acc[i, 1] += c1 * dt
    acc[i, 2] += c2 * dt
    # gyro: SF x, y, z; misalignment xy, xz, yx, yz, zx, zy
    acc[i, 3] += c0 * gx
    acc[i, 4] += c1 * gy
    acc[i, 5] += c2 * gz
    acc[i, 6] += c0 * gy
    acc[i, 7] += c0 * gz
    acc[i, 8] += c1 * gx
    acc[i, 9] += c1 * gz
    acc[i, 10] += c2 * gx
    acc[i, 11] += c2 * gy
    # accel: SF x, y, z; misalignment yx, zx, zy
    acc[i, 12] += c0 * ax
    acc[i, 13] += c1 * ay
    acc[i, 14] += c2 * az
    acc[i, 15] += c1 * ax
    acc[i, 16] += c2 * ax
    acc[i, 17] += c2 * ay


@njit(cache=True, nogil=True)
def accumulate_mean(acc: np.ndarray, c0: tuple, c1: tuple, gx: float, gy: float,
                    gz: float, ax: float, ay: float, az: float, dt: float) -> None:
    """One sample's terms with C_r^n over the sample taken as the mean of its two ends
    (``dcm_rows`` before and after the strapdown step)."""
    for i in range(3):
        accumulate_row(acc, i, 0.5 * (c0[3 * i] + c1[3 * i]),
                       0.5 * (c0[3 * i + 1] + c1[3 * i + 1]),
                       0.5 * (c0[3 * i + 2] + c1[3 * i + 2]), gx, gy, gz, ax, ay, az, dt)


@njit(cache=True, nogil=True)
def _accumulate(acc: np.ndarray, c: np.ndarray, gx: float, gy: float, gz: float,
                ax: float, ay: float, az: float, dt: float) -> None:
    """One sample's terms with C_r^n ``c`` (3, 3)."""
    for i in range(3):
        accumulate_row(acc, i, c[i, 0], c[i, 1], c[i, 2], gx, gy, gz, ax, ay, az, dt)


@njit(cache=True, nogil=True)
def _pattern(m: np.ndarray, cols: np.ndarray, cnt: np.ndarray) -> None:
    """The nonzero columns of each row of ``m``: ``cols[i, :cnt[i]]``."""
    for i in range(m.shape[0]):
        c = 0
        for b in range(m.shape[1]):
            if m[i, b] != 0.0:
                cols[i, c] = b
                c += 1
        cnt[i] = c


@njit(cache=True, nogil=True)
def propagate_covariance(p: np.ndarray, ft: np.ndarray, q: np.ndarray, t_s: float) -> None:
    """P <- Phi P Phi^T + Q t_s, symmetrised, in place, with Phi = I + A and
    A = F t + (F t)^2 / 2 (``ft`` = F t, ``q`` the noise PSD).

    F t is sparse: the constant biases, scale factors and misalignments have no dynamics
    (zero rows), and the shaping states one or two terms a row. So is A, and
    Phi P Phi^T = P + A P + (A P)^T + A P A^T changes P only on A's nonzero rows R and
    their columns (the rest gets Q t alone): A P is needed on R, A P A^T on R x R, each
    a sum over A's nonzeros only (held as column and value pairs)."""
    n = p.shape[0]
    fcols = np.empty((n, n), np.int64)
    fcnt = np.empty(n, np.int64)
    _pattern(ft, fcols, fcnt)
    rows = np.empty(n, np.int64)
    r = 0
    for a in range(n):
        if fcnt[a]:
            rows[r] = a
            r += 1
    # A on R: a row of F t plus half its product with F t, then its nonzeros
    acol = np.empty((r, n), np.int64)
    aval = np.empty((r, n))
    acnt = np.empty(r, np.int64)
    w = np.empty(n)
    for i in range(r):
        a = rows[i]
        for b in range(n):
            w[b] = ft[a, b]
        for kk in range(fcnt[a]):
            k = fcols[a, kk]
            c = 0.5 * ft[a, k]
            for m in range(fcnt[k]):
                b = fcols[k, m]
                w[b] += c * ft[k, b]
        c = 0
        for b in range(n):
            if w[b] != 0.0:
                acol[i, c] = b
                aval[i, c] = w[b]
                c += 1
        acnt[i] = c
    ap = np.zeros((r, n))  # (A P) on R
    for i in range(r):
        for kk in range(acnt[i]):
            k = acol[i, kk]
            c = aval[i, kk]
            for b in range(n):
                ap[i, b] += c * p[k, b]
    for a in range(n):  # + Q t everywhere, symmetrised (an update leaves P a rounding
        p[a, a] += q[a, a] * t_s  # off symmetric)
        for b in range(a + 1, n):
            v = 0.5 * ((p[a, b] + q[a, b] * t_s) + (p[b, a] + q[b, a] * t_s))
            p[a, b] = v
            p[b, a] = v
    at = np.empty(n, np.int64)  # the position in R of a row of P, or -1
    for a in range(n):
        at[a] = -1
    for i in range(r):
        at[rows[i]] = i
    for i in range(r):  # rows and columns R: + A P + (A P)^T + A P A^T (P is symmetric now)
        ri = rows[i]
        for b in range(n):
            j = at[b]
            if 0 <= j < i:  # the pair was done from row b
                continue
            v = p[ri, b] + ap[i, b]
            if j >= 0:
                apa = 0.0
                for kk in range(acnt[j]):
                    apa += ap[i, acol[j, kk]] * aval[j, kk]
                v += ap[j, ri] + apa
            p[ri, b] = v
            p[b, ri] = v

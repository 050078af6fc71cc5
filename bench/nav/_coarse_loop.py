"""Compiled (numba) loop of the coarse alignment (bench/nav/coarse.py): the gyro-only
attitude in the inertial frame i0 and the integrated specific force, sampled at marks."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from bench.nav._chain_f import dcm_rows
from bench.nav._loop import put_row


@njit(cache=True, nogil=True)
def coarse_loop(dtheta: np.ndarray, dv: np.ndarray, marks: np.ndarray,
                q_out: np.ndarray, u_out: np.ndarray) -> None:
    """Gyro-only attitude C_r^r0 (quaternion, inertial) and the integrated specific force
    u_r0(t) = int C_r^r0 f^r dt; both sampled after sample ``marks[j] - 1``."""
    s = np.zeros(10)
    s[0] = 1.0
    pg = np.zeros(3)
    u = np.zeros(3)
    m = 0
    for k in range(dtheta.shape[0]):
        gx, gy, gz = dtheta[k, 0], dtheta[k, 1], dtheta[k, 2]
        ax, ay, az = dv[k, 0], dv[k, 1], dv[k, 2]
        cx = gy * az - gz * ay
        cy = gz * ax - gx * az
        cz = gx * ay - gy * ax
        rx = ax + 0.5 * cx + (gy * cz - gz * cy) / 12.0
        ry = ay + 0.5 * cy + (gz * cx - gx * cz) / 12.0
        rz = az + 0.5 * cz + (gx * cy - gy * cx) / 12.0
        c = dcm_rows(s)
        u[0] += c[0] * rx + c[1] * ry + c[2] * rz
        u[1] += c[3] * rx + c[4] * ry + c[5] * rz
        u[2] += c[6] * rx + c[7] * ry + c[8] * rz
        phx = gx + (pg[1] * gz - pg[2] * gy) / 12.0
        phy = gy + (pg[2] * gx - pg[0] * gz) / 12.0
        phz = gz + (pg[0] * gy - pg[1] * gx) / 12.0
        a2 = phx * phx + phy * phy + phz * phz
        hh = math.sqrt(a2)
        cc = math.cos(0.5 * hh)
        sn = 0.5 - a2 / 48.0 if hh < 1e-8 else math.sin(0.5 * hh) / hh
        b0, b1, b2, b3 = cc, sn * phx, sn * phy, sn * phz
        q0, q1, q2, q3 = s[0], s[1], s[2], s[3]
        t0 = q0 * b0 - q1 * b1 - q2 * b2 - q3 * b3
        t1 = q0 * b1 + q1 * b0 + q2 * b3 - q3 * b2
        t2 = q0 * b2 - q1 * b3 + q2 * b0 + q3 * b1
        t3 = q0 * b3 + q1 * b2 - q2 * b1 + q3 * b0
        nrm = 1.0 / math.sqrt(t0 * t0 + t1 * t1 + t2 * t2 + t3 * t3)
        s[0], s[1], s[2], s[3] = t0 * nrm, t1 * nrm, t2 * nrm, t3 * nrm
        pg[0], pg[1], pg[2] = gx, gy, gz
        while m < marks.shape[0] and marks[m] == k + 1:
            put_row(q_out, m, s)
            put_row(u_out, m, u)
            m += 1

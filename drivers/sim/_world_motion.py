"""The motion of the simulated world at one instant: the compiled (numba) physics
helpers of ``_world_loop``.

Kinematics (conventions.md frames, n = N-U-E):
- base attitude C_b^n = R_y(-h) R_z(p) R_x(r) with sinusoidal sway on h, p, r, and
  w_nb^b = [rd - hd sin p, -hd cos p cos r + pd sin r, hd cos p sin r + pd cos r];
- C_r^b = R_x(outer) R_y(inner), w_br^r = [wo cos(inner), wi, wo sin(inner)];
- IMU offset from the site p^n = C_b^n L^b + x_vib^n, with v^n and a^n its analytic
  derivatives (small-displacement model: lat/lon/height follow p^n to first order);
- w_ir^r = C_n^r (w_ie^n + w_en^n) + C_b^r w_nb^b + w_br^r;
- f^r = C_n^r (a^n + (2 w_ie^n + w_en^n) x v^n - g^n), g = WGS-84 normal gravity at
  the IMU's position (``bench.nav.earth.gravity_s2``, compiled by ``bench.nav._loop``).

sin/cos of the swaying attitude come from the rest attitude's by the addition theorem
and a Taylor series of the small sway angle, the latitude's likewise around the site; a
resting gimbal axis' trig is computed once per segment. Helpers called per node take
scalars and tuples only: numba reference-counts the array arguments of inlined helpers,
which doubled the kernel's time. ``_axis_trig``, ``_attitude`` and ``_core`` are compiled
on their own and inlined by LLVM, so that on a cold cache another process can compile
them while the kernel's front end runs (drivers/sim/kernels.py). No fastmath: the
results must be bit-reproducible.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from bench.nav._loop import gravity_nb, gravity_s2
from bench.nav.earth import EARTH_RATE_RAD_S as _OMEGA

_DEG = math.pi / 180.0
SERIES_MAX_RAD = 0.3  # _sincos_small is exact to < 1e-19 below this; beyond: libm
# the helpers are called from compiled code only: no Python or C entry points to compile
HELPER = {"no_cpython_wrapper": True, "no_cfunc_wrapper": True}
# compiled on their own, inlined by LLVM (its own heuristics would keep some calls)
INLINED = {**HELPER, "forceinline": True}


@njit(cache=True, inline="always")
def _sincos_small(x: float) -> tuple[float, float]:
    """(sin x, cos x) by Taylor series to x^15 / x^14, for |x| <= SERIES_MAX_RAD."""
    x2 = x * x
    s = x + x * x2 * (-1.0 / 6.0 + x2 * (1.0 / 120.0 + x2 * (-1.0 / 5040.0 + x2 * (
        1.0 / 362880.0 + x2 * (-1.0 / 39916800.0 + x2 * (1.0 / 6227020800.0 + x2 * (
            -1.0 / 1307674368000.0)))))))
    c = 1.0 + x2 * (-0.5 + x2 * (1.0 / 24.0 + x2 * (-1.0 / 720.0 + x2 * (
        1.0 / 40320.0 + x2 * (-1.0 / 3628800.0 + x2 * (1.0 / 479001600.0 + x2 * (
            -1.0 / 87178291200.0)))))))
    return s, c


@njit(cache=True, inline="always")
def _row(seg: np.ndarray, j: int) -> tuple[float, float, float, float, float]:
    """Segment row j as scalars: (t0_s, angle0_deg, rate0_deg_s, accel_deg_s2, angle0 mod
    360 deg)."""
    return seg[j, 0], seg[j, 1], seg[j, 2], seg[j, 3], seg[j, 4]


@njit(cache=True, inline="always")
def _axis_at(row, t: float) -> tuple[float, float, float]:
    """(angle_deg reduced mod 360 at the segment start, unwrapped angle_deg, rate_deg_s)."""
    tau = t - row[0]
    move = row[2] * tau + 0.5 * row[3] * tau * tau
    return row[4] + move, row[1] + move, row[2] + row[3] * tau


@njit(cache=True, nogil=True, **HELPER)
def _seed(pc: np.ndarray, ps: np.ndarray, par: np.ndarray, t: float) -> None:
    """(cos, sin) of omega t + phase of every sinusoid, exact trig."""
    for j in range(par.shape[0]):
        arg = par[j, 0] * t + par[j, 1]
        pc[j], ps[j] = math.cos(arg), math.sin(arg)


@njit(cache=True, nogil=True, **INLINED)
def _attitude(x_h, x_p, x_r, euler0, trig0, series):
    """(sin, cos) of h, p, r = rest attitude euler0 (a tuple) + sway; trig0 = those of the
    rest attitude. series: by the addition theorem and _sincos_small of the sway angle;
    else libm."""
    sh, ch, sp, cp, sr, cr = trig0
    if series:
        s_, c_ = _sincos_small(x_h)
        sh, ch = sh * c_ + ch * s_, ch * c_ - sh * s_
        s_, c_ = _sincos_small(x_p)
        sp, cp = sp * c_ + cp * s_, cp * c_ - sp * s_
        s_, c_ = _sincos_small(x_r)
        return sh, ch, sp, cp, sr * c_ + cr * s_, cr * c_ - sr * s_
    h, p, r = euler0[0] + x_h, euler0[1] + x_p, euler0[2] + x_r
    return math.sin(h), math.cos(h), math.sin(p), math.cos(p), math.sin(r), math.cos(r)


@njit(cache=True, nogil=True, **INLINED)
def _core(mot, swaying, moving, lever, site, exact, gim, rates):
    """(w_ir^r, f^r, C_b^n row-major, v^n, lat, height, east offset m) from the base
    motion mot = (sin, cos of h, p, r; hd, pd, rd; hdd, pdd, rdd; vibration displacement,
    velocity, acceleration in n), the lever arm, the site (_site) and the gimbal gim =
    (sin, cos inner; sin, cos outer; rates rad/s). exact: libm latitude trig; rates:
    False for the truth alone (w, f returned as 0)."""
    sh, ch, sp, cp, sr, cr = mot[0], mot[1], mot[2], mot[3], mot[4], mot[5]
    hd, pd, rd, hdd, pdd, rdd = mot[6], mot[7], mot[8], mot[9], mot[10], mot[11]
    lat0, h0, rm0, rn0, sl0, cl0 = site[0], site[1], site[2], site[3], site[4], site[5]
    si, ci, so, co, wi, wo = gim
    # C_b^n = R_y(-h) R_z(p) R_x(r)
    b00, b01, b02 = ch * cp, -ch * sp * cr - sh * sr, ch * sp * sr - sh * cr
    b10, b11, b12 = sp, cp * cr, -cp * sr
    b20, b21, b22 = sh * cp, -sh * sp * cr + ch * sr, sh * sp * sr + ch * cr
    wb0, wb1, wb2 = rd - hd * sp, -hd * cp * cr + pd * sr, hd * cp * sr + pd * cr
    # IMU position offset, velocity and acceleration in n
    pn0 = pn1 = pn2 = vn0 = vn1 = vn2 = an0 = an1 = an2 = 0.0
    l0, l1, l2 = lever
    if l0 != 0.0 or l1 != 0.0 or l2 != 0.0:
        pn0, pn1, pn2 = (b00 * l0 + b01 * l1 + b02 * l2, b10 * l0 + b11 * l1 + b12 * l2,
                         b20 * l0 + b21 * l1 + b22 * l2)
        if swaying:
            u0, u1, u2 = wb1 * l2 - wb2 * l1, wb2 * l0 - wb0 * l2, wb0 * l1 - wb1 * l0  # w x L
            vn0, vn1, vn2 = (b00 * u0 + b01 * u1 + b02 * u2, b10 * u0 + b11 * u1 + b12 * u2,
                             b20 * u0 + b21 * u1 + b22 * u2)
            if rates:
                wd0 = rdd - hdd * sp - hd * pd * cp
                wd1 = (-hdd * cp * cr + hd * pd * sp * cr + hd * cp * sr * rd + pdd * sr
                       + pd * cr * rd)
                wd2 = (hdd * cp * sr - hd * pd * sp * sr + hd * cp * cr * rd + pdd * cr
                       - pd * sr * rd)
                e0 = wd1 * l2 - wd2 * l1 + wb1 * u2 - wb2 * u1  # wd x L + w x (w x L)
                e1 = wd2 * l0 - wd0 * l2 + wb2 * u0 - wb0 * u2
                e2 = wd0 * l1 - wd1 * l0 + wb0 * u1 - wb1 * u0
                an0, an1, an2 = (b00 * e0 + b01 * e1 + b02 * e2,
                                 b10 * e0 + b11 * e1 + b12 * e2, b20 * e0 + b21 * e1 + b22 * e2)
    pn0, pn1, pn2 = pn0 + mot[12], pn1 + mot[13], pn2 + mot[14]
    vn0, vn1, vn2 = vn0 + mot[15], vn1 + mot[16], vn2 + mot[17]
    an0, an1, an2 = an0 + mot[18], an1 + mot[19], an2 + mot[20]
    lat, hgt = site[6], site[7]
    if moving:
        lat = lat0 + pn0 / (rm0 + h0)
        hgt = h0 + pn1
    if not rates:
        return (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, b00, b01, b02, b10, b11, b12, b20, b21, b22,
                vn0, vn1, vn2, lat, hgt, pn2)
    if moving:
        if exact:
            g = gravity_nb(lat, hgt)
            wie0, wie1 = _OMEGA * math.cos(lat), _OMEGA * math.sin(lat)
            tl = math.tan(lat)
            wen0 = vn2 / (rn0 + hgt)
            wen1 = vn2 * tl / (rn0 + hgt)
            wen2 = -vn0 / (rm0 + hgt)
        else:  # sin/cos(lat0 + d) by the addition theorem; d ~ 1e-7 rad
            d = pn0 / (rm0 + h0)
            if abs(d) < 1e-4:  # 600 m: two terms are exact to < 1e-17
                sd, cd = d - d * d * d * (1.0 / 6.0), 1.0 - 0.5 * d * d
            else:
                sd, cd = _sincos_small(d)
            slat, clat = sl0 * cd + cl0 * sd, cl0 * cd - sl0 * sd
            g = gravity_s2(slat * slat, hgt)
            wie0, wie1 = _OMEGA * clat, _OMEGA * slat
            irn, irm = 1.0 / (rn0 + hgt), 1.0 / (rm0 + hgt)
            wen0 = vn2 * irn
            wen1 = wen0 * slat / clat
            wen2 = -vn0 * irm
    else:  # the IMU does not move: position, gravity and Earth rate are constants
        g, wie0, wie1 = site[8], site[9], site[10]
        wen0 = wen1 = wen2 = 0.0
    win0, win1, win2 = wie0 + wen0, wie1 + wen1, wen2
    # specific force in n: a + (2 w_ie + w_en) x v - g^n, g^n = [0, -g, 0]
    q0, q1, q2 = 2.0 * wie0 + wen0, 2.0 * wie1 + wen1, wen2
    fn0 = an0 + (q1 * vn2 - q2 * vn1)
    fn1 = an1 + (q2 * vn0 - q0 * vn2) + g
    fn2 = an2 + (q0 * vn1 - q1 * vn0)
    # into b: C_n^b w_in^n + w_nb^b, and C_n^b f^n
    x0 = b00 * win0 + b10 * win1 + b20 * win2 + wb0
    x1 = b01 * win0 + b11 * win1 + b21 * win2 + wb1
    x2 = b02 * win0 + b12 * win1 + b22 * win2 + wb2
    y0 = b00 * fn0 + b10 * fn1 + b20 * fn2
    y1 = b01 * fn0 + b11 * fn1 + b21 * fn2
    y2 = b02 * fn0 + b12 * fn1 + b22 * fn2
    # into r: C_b^r = R_y(ti)^T R_x(to)^T, then + w_br^r = [wo cos ti, wi, wo sin ti]
    x1, x2 = co * x1 + so * x2, -so * x1 + co * x2
    y1, y2 = co * y1 + so * y2, -so * y1 + co * y2
    return (ci * x0 - si * x2 + wo * ci, x1 + wi, si * x0 + ci * x2 + wo * si,
            ci * y0 - si * y2, y1, si * y0 + ci * y2,
            b00, b01, b02, b10, b11, b12, b20, b21, b22, vn0, vn1, vn2, lat, hgt, pn2)


@njit(cache=True, inline="always")
def _truth_out(out, gim, c_rn, state, s, ai_deg, ao_deg, lon):
    """C_r^n = C_b^n C_r^b (C_r^b = R_x(to) R_y(ti)) into row s, the state into column s
    of the (8, n) state (one contiguous row per quantity)."""
    si, ci, so, co = gim[0], gim[1], gim[2], gim[3]
    g = ((ci, 0.0, si), (so * si, co, -so * ci), (-co * si, so, co * ci))
    for a in range(3):
        for b in range(3):
            c_rn[s, a, b] = (out[6 + 3 * a] * g[0][b] + out[7 + 3 * a] * g[1][b]
                             + out[8 + 3 * a] * g[2][b])
    state[0, s], state[1, s] = ai_deg, ao_deg
    state[2, s], state[3, s], state[4, s] = out[15], out[16], out[17]
    state[5, s], state[6, s], state[7, s] = out[18], lon, out[19]


@njit(cache=True, nogil=True, **INLINED)
def _axis_trig(row, t, j, cache):
    """(sin, cos, unwrapped angle deg, rate rad/s, cache) of an axis at t in segment j;
    cache = (j, sin, cos) of the last resting segment: its trig is computed once."""
    a_mod, a_deg, r_deg = _axis_at(row, t)
    if row[2] == 0.0 and row[3] == 0.0:
        if cache[0] != j:
            cache = (j, math.sin(a_mod * _DEG), math.cos(a_mod * _DEG))
        return cache[1], cache[2], a_deg, r_deg * _DEG, cache
    return math.sin(a_mod * _DEG), math.cos(a_mod * _DEG), a_deg, r_deg * _DEG, cache


@njit(cache=True, inline="always")
def _site(lat0, h0, rm0, rn0, geo):
    """Site constants for _core: lat0, h0, rm0, rn0, sin/cos lat0, then the static IMU's
    lat, height, gravity, Earth rate north/up (geo[6], geo[8:12])."""
    return (lat0, h0, rm0, rn0, math.sin(lat0), math.cos(lat0), geo[6], geo[8], geo[9],
            geo[10], geo[11])


@njit(cache=True, nogil=True, **HELPER)
def _advance(seg: np.ndarray, j: int, t: float) -> int:
    while j + 1 < seg.shape[0] and seg[j + 1, 0] <= t:
        j += 1
    return j


@njit(cache=True, nogil=True, **HELPER)
def _collect(seg: np.ndarray, j: int, ta: float, tb: float, bp: np.ndarray, nb: int) -> int:
    """Append the segment starts of seg strictly inside (ta, tb) to bp[nb:]."""
    jj = j + 1
    while jj < seg.shape[0] and seg[jj, 0] < tb and nb < 62:
        if seg[jj, 0] > ta:
            bp[nb] = seg[jj, 0]
            nb += 1
        jj += 1
    return nb


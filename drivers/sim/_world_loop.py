"""The compiled inner loop of the simulated world (numba, cache=True).

For each sample slot [k/rate, (k+1)/rate] it integrates the true sensor-frame angular
rate w_ir^r and specific force f^r by Gauss-Legendre quadrature over the analytic motion,
split at the gimbal profile breakpoints, then applies the error model, noise and
quantisation, and records the truth at the end of the slot.

Kinematics (conventions.md frames, n = N-U-E):
- base attitude C_b^n = R_y(-h) R_z(p) R_x(r) with sinusoidal sway on h, p, r, and
  w_nb^b = [rd - hd sin p, -hd cos p cos r + pd sin r, hd cos p sin r + pd cos r];
- C_r^b = R_x(outer) R_y(inner), w_br^r = [wo cos(inner), wi, wo sin(inner)];
- IMU offset from the site p^n = C_b^n L^b + x_vib^n, with v^n and a^n its analytic
  derivatives (small-displacement model: lat/lon/height follow p^n to first order);
- w_ir^r = C_n^r (w_ie^n + w_en^n) + C_b^r w_nb^b + w_br^r;
- f^r = C_n^r (a^n + (2 w_ie^n + w_en^n) x v^n - g^n), g = WGS-84 normal gravity at
  the IMU's position.

The same physics, evaluated with less trig (the disturbed base was 5x slower than the
static one): the sway and vibration sinusoids are phasors (cos, sin of omega t + phase) at
each slot start, turned by a fixed rotation per Gauss node and per slot, and re-seeded
from exact trig at every slot index divisible by SEED_EVERY (drift < 1e-14; the values do
not depend on how ``step`` is chunked). sin/cos of the swaying attitude come from the
rest attitude's by the addition theorem and a Taylor series of the small sway angle, the
latitude's likewise around the site; a resting gimbal axis' trig is computed once per
segment. Slots split by a profile breakpoint, and ``eval_at``, use exact trig at every
node. Helpers called per node take scalars and tuples only: numba reference-counts the
array arguments of inlined helpers, which doubled the kernel's time.
No fastmath: the results must be bit-reproducible.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from bench.nav import earth

_OMEGA = earth.EARTH_RATE_RAD_S
_A = earth.SEMI_MAJOR_M
_F = earth.FLATTENING
_E2 = earth.ECC2
_GE = earth._GAMMA_E
_KS = earth._K_SOMIGLIANA
_MR = earth._M_RATIO
_DEG = math.pi / 180.0
SEED_EVERY = 64      # slots between exact re-seeds of the phasors (bounds their drift)
SERIES_MAX_RAD = 0.3  # _sincos_small is exact to < 1e-19 below this; beyond: libm


@njit(cache=True, inline="always")
def _gravity_s2(s2: float, h: float) -> float:
    """WGS-84 normal gravity from sin^2(lat) and height (bench.nav.earth.gravity)."""
    g0 = _GE * (1.0 + _KS * s2) / math.sqrt(1.0 - _E2 * s2)
    hr = h / _A
    return g0 * (1.0 - 2.0 * hr * (1.0 + _F + _MR - 2.0 * _F * s2) + 3.0 * hr * hr)


@njit(cache=True, nogil=True)
def gravity_nb(lat: float, h: float) -> float:
    """WGS-84 normal gravity, the same formula as bench.nav.earth.gravity."""
    return _gravity_s2(math.sin(lat) ** 2, h)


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


@njit(cache=True, nogil=True)
def _params(sway, has_sway, vib, has_vib):
    """The base's sinusoids as rows (omega rad/s, phase rad, amp, amp omega, -amp omega^2):
    sway roll, pitch, yaw (amp rad) if swaying, then the vibration rows axis*nc + c (amp m);
    with nsw (3 or 0), nc (vibration components per axis) and whether every sway
    amplitude is within SERIES_MAX_RAD."""
    nsw = 3 if has_sway else 0
    nc = vib.shape[0] // 3 if has_vib else 0
    par = np.empty((nsw + 3 * nc, 5))
    small = True
    for j in range(par.shape[0]):
        src = sway[j] if j < nsw else vib[j - nsw]
        amp, om = src[0], src[1]
        par[j, 0], par[j, 1], par[j, 2], par[j, 3], par[j, 4] = (om, src[2], amp, amp * om,
                                                                 -amp * om * om)
        small = small and (j >= nsw or abs(amp) <= SERIES_MAX_RAD)
    return par, nsw, nc, small


@njit(cache=True, nogil=True)
def _seed(pc: np.ndarray, ps: np.ndarray, par: np.ndarray, t: float) -> None:
    """(cos, sin) of omega t + phase of every sinusoid, exact trig."""
    for j in range(par.shape[0]):
        arg = par[j, 0] * t + par[j, 1]
        pc[j], ps[j] = math.cos(arg), math.sin(arg)


@njit(cache=True, inline="always")
def _attitude(x_h, x_p, x_r, euler0, trig0, series):
    """(sin, cos) of h, p, r = rest attitude + sway; trig0 = those of the rest attitude.
    series: by the addition theorem and _sincos_small of the sway angle; else libm."""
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


@njit(cache=True, inline="always")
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
            g = _gravity_s2(slat * slat, hgt)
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
    """C_r^n = C_b^n C_r^b (C_r^b = R_x(to) R_y(ti)) and the state into row s."""
    si, ci, so, co = gim[0], gim[1], gim[2], gim[3]
    g = ((ci, 0.0, si), (so * si, co, -so * ci), (-co * si, so, co * ci))
    for a in range(3):
        for b in range(3):
            c_rn[s, a, b] = (out[6 + 3 * a] * g[0][b] + out[7 + 3 * a] * g[1][b]
                             + out[8 + 3 * a] * g[2][b])
    state[s, 0], state[s, 1] = ai_deg, ao_deg
    state[s, 2], state[s, 3], state[s, 4] = out[15], out[16], out[17]
    state[s, 5], state[s, 6], state[s, 7] = out[18], lon, out[19]


@njit(cache=True, inline="always")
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


@njit(cache=True, nogil=True)
def _advance(seg: np.ndarray, j: int, t: float) -> int:
    while j + 1 < seg.shape[0] and seg[j + 1, 0] <= t:
        j += 1
    return j


@njit(cache=True, nogil=True)
def _collect(seg: np.ndarray, j: int, ta: float, tb: float, bp: np.ndarray, nb: int) -> int:
    """Append the segment starts of seg strictly inside (ta, tb) to bp[nb:]."""
    jj = j + 1
    while jj < seg.shape[0] and seg[jj, 0] < tb and nb < 62:
        if seg[jj, 0] > ta:
            bp[nb] = seg[jj, 0]
            nb += 1
        jj += 1
    return nb


@njit(cache=True, nogil=True)
def eval_at(t, seg_i, seg_o, euler0, sway, has_sway, lever, vib, has_vib, lat0, lon0, h0,
            rm0, rn0, geo):
    """(w_ir^r, f^r, C_r^n, state) at one time t, exact trig (for truth_at and tests);
    state = [inner_deg, outer_deg, vn, vu, ve, lat, lon, h]. The kernel's own code path
    with one node at t."""
    z3, e3 = np.zeros((3, 3)), np.zeros(3)
    w, f, c, st = np.empty((1, 3)), np.empty((1, 3)), np.empty((1, 3, 3)), np.empty((1, 8))
    one = w.shape[0]  # not the literal 1: that would compile _run a second time
    _run(one - 1, one, 1.0, np.zeros(1), np.zeros(1), seg_i, seg_o, euler0, sway, has_sway, lever,
         vib, has_vib, lat0, lon0, h0, rm0, rn0, geo, z3, z3, e3, e3, np.zeros((0, 12)),
         np.zeros(5), np.zeros(6), np.zeros(2), np.zeros(6), w, f, np.empty((1, 3)),
         np.empty((1, 3)), c, st, t)
    return w[0], f[0], c[0], st[0]


@njit(cache=True, nogil=True)
def run_world(k0, n, rate_hz, gl_x, gl_w, seg_i, seg_o, euler0, sway, has_sway, lever,
              vib, has_vib, lat0, lon0, h0, rm0, rn0, geo,
              m_g, m_a, drift, bias, z, noise_par, gm, quantum, resid,
              true_dth, true_dv, meas_dth, meas_dv, c_rn_out, state_out):
    """Fill the (n, ...) output arrays for sample slots k0 .. k0+n-1.

    z: (n, 12) standard normals or (0, 12) for no noise; noise_par = [arw per sample rad,
    vrw per sample m/s, gm_phi, gm_q_gyro rad/s, gm_q_accel m/s^2]; gm (6,) and resid (6,)
    are the Gauss-Markov bias and quantisation remainder states, updated in place.
    """
    _run(k0, n, rate_hz, gl_x, gl_w, seg_i, seg_o, euler0, sway, has_sway, lever, vib,
         has_vib, lat0, lon0, h0, rm0, rn0, geo, m_g, m_a, drift, bias, z, noise_par, gm,
         quantum, resid, true_dth, true_dv, meas_dth, meas_dv, c_rn_out, state_out, math.nan)


@njit(cache=True, nogil=True)
def _run(k0, n, rate_hz, gl_x, gl_w, seg_i, seg_o, euler0, sway, has_sway, lever,
         vib, has_vib, lat0, lon0, h0, rm0, rn0, geo,
         m_g, m_a, drift, bias, z, noise_par, gm, quantum, resid,
         true_dth, true_dv, meas_dth, meas_dv, c_rn_out, state_out, t_at):
    """run_world; with t_at not NaN (eval_at): one slot of one exact node at t_at, its
    rates as the increments (weight 1), and the truth there."""
    dt = 1.0 / rate_hz
    nq = gl_x.shape[0]
    moving = has_sway or has_vib
    lev = (lever[0], lever[1], lever[2])
    site = _site(lat0, h0, rm0, rn0, geo)
    lon_scale = (rn0 + h0) * math.cos(lat0)
    trig0 = (geo[0], geo[1], geo[2], geo[3], geo[4], geo[5])
    par, nsw, nc, small = _params(sway, has_sway, vib, has_vib)
    nj = par.shape[0]
    a0, a1, a2 = par[:, 2].copy(), par[:, 3].copy(), par[:, 4].copy()  # x, xd, xdd amps
    rc, rs = np.empty((nq + 1, nj)), np.empty((nq + 1, nj))  # slot start -> node q, tb
    for q in range(nq + 1):
        frac = 0.5 * (1.0 + gl_x[q]) if q < nq else 1.0
        for j in range(nj):
            rc[q, j], rs[q, j] = math.cos(par[j, 0] * frac * dt), math.sin(par[j, 0] * frac * dt)
    pc, ps = np.empty(nj), np.empty(nj)  # phasors at the slot start
    ca, sa = np.empty(nj), np.empty(nj)  # at a node
    mx = 63 * nq + 1  # nodes of a slot: <= 63 sub-intervals, then the slot end
    nt, nw = np.empty(mx), np.empty(mx)  # node time s, weight s
    nsi, nso, nrow = (np.empty(mx, np.int64), np.empty(mx, np.int64),
                      np.empty(mx, np.int64))  # segments; phasor row (-1: exact trig)
    bp = np.empty(64)
    v = np.empty(9)  # vibration displacement, velocity, acceleration in n at a node
    ji = jo = cur_i = cur_o = 0
    row_i, row_o = _row(seg_i, 0), _row(seg_o, 0)
    cache_i = cache_o = (-1, 0.0, 1.0)
    use_noise = z.shape[0] > 0
    # from the last slot index divisible by SEED_EVERY: the same phasors however chunked
    for k in range(k0 // SEED_EVERY * SEED_EVERY, k0 + n):
        if k % SEED_EVERY == 0:
            _seed(pc, ps, par, k / rate_hz)
        else:  # advance the phasors by one slot
            for j in range(nj):
                pc[j], ps[j] = (pc[j] * rc[nq, j] - ps[j] * rs[nq, j],
                                ps[j] * rc[nq, j] + pc[j] * rs[nq, j])
        if k < k0:
            continue
        s = k - k0
        ta = k / rate_hz
        tb = (k + 1) / rate_hz
        ji = _advance(seg_i, ji, ta)
        jo = _advance(seg_o, jo, ta)
        # breakpoints strictly inside (ta, tb), sorted
        bp[0] = ta
        nb = _collect(seg_o, jo, ta, tb, bp, _collect(seg_i, ji, ta, tb, bp, 1))
        bp[nb] = tb
        nb += 1
        for a in range(2, nb - 1):  # insertion sort of the interior points
            x = bp[a]
            b = a - 1
            while b >= 1 and bp[b] > x:
                bp[b + 1] = bp[b]
                b -= 1
            bp[b + 1] = x
        # the nodes: an unsplit slot's from the phasors, a split slot's by exact trig
        nn = 0
        pi_, po_ = ji, jo
        if t_at == t_at:  # eval_at: exact, and the truth at the same time
            nt[0], nw[0], nrow[0], nrow[1], nt[1] = t_at, 1.0, -1, -1, t_at
            nsi[0] = nsi[1] = _advance(seg_i, 0, t_at)
            nso[0] = nso[1] = _advance(seg_o, 0, t_at)
            nb, nn = 1, 2  # no sub-intervals below
        for iv in range(nb - 1):
            u0, u1 = bp[iv], bp[iv + 1]
            if u1 <= u0:
                continue
            half = 0.5 * (u1 - u0)
            mid = 0.5 * (u0 + u1)
            pi_ = _advance(seg_i, pi_, mid)
            po_ = _advance(seg_o, po_, mid)
            for q in range(nq):
                nt[nn], nw[nn], nsi[nn], nso[nn] = mid + half * gl_x[q], half * gl_w[q], pi_, po_
                nrow[nn] = q if nb == 2 else -1
                nn += 1
        if t_at != t_at:  # the slot end
            nt[nn], nsi[nn], nso[nn], nrow[nn] = tb, _advance(seg_i, pi_, tb), _advance(
                seg_o, po_, tb), nq
            nn += 1
        sw0 = sw1 = sw2 = sf0 = sf1 = sf2 = 0.0
        for m in range(nn):
            t, q = nt[m], nrow[m]
            if nsi[m] != cur_i:
                cur_i = nsi[m]
                row_i = _row(seg_i, cur_i)
            if nso[m] != cur_o:
                cur_o = nso[m]
                row_o = _row(seg_o, cur_o)
            si, ci, ai_deg, wi, cache_i = _axis_trig(row_i, t, cur_i, cache_i)
            so, co, ao_deg, wo, cache_o = _axis_trig(row_o, t, cur_o, cache_o)
            if q < 0:
                _seed(ca, sa, par, t)
            else:
                for j in range(nj):
                    ca[j] = pc[j] * rc[q, j] - ps[j] * rs[q, j]
                    sa[j] = ps[j] * rc[q, j] + pc[j] * rs[q, j]
            # the base motion
            sh, ch, sp, cp, sr, cr = trig0
            xd0 = xd1 = xd2 = xdd0 = xdd1 = xdd2 = 0.0  # roll, pitch, yaw
            if nsw:
                xd0, xd1, xd2 = a1[0] * ca[0], a1[1] * ca[1], a1[2] * ca[2]
                xdd0, xdd1, xdd2 = a2[0] * sa[0], a2[1] * sa[1], a2[2] * sa[2]
                sh, ch, sp, cp, sr, cr = _attitude(a0[2] * sa[2], a0[1] * sa[1],
                                                   a0[0] * sa[0], euler0, trig0,
                                                   small and q >= 0)
            for ax in range(3):
                xp = xv = xa = 0.0
                for j in range(nsw + ax * nc, nsw + (ax + 1) * nc):
                    xp += a0[j] * sa[j]
                    xv += a1[j] * ca[j]
                    xa += a2[j] * sa[j]
                v[ax], v[3 + ax], v[6 + ax] = xp, xv, xa
            out = _core((sh, ch, sp, cp, sr, cr, xd2, xd1, xd0, xdd2, xdd1, xdd0, v[0], v[1],
                         v[2], v[3], v[4], v[5], v[6], v[7], v[8]), has_sway, moving, lev,
                        site, q < 0, (si, ci, so, co, wi, wo), m < nn - 1)
            if m < nn - 1:
                wq = nw[m]
                sw0, sw1, sw2 = sw0 + wq * out[0], sw1 + wq * out[1], sw2 + wq * out[2]
                sf0, sf1, sf2 = sf0 + wq * out[3], sf1 + wq * out[4], sf2 + wq * out[5]
            else:  # the truth at the slot end
                lon = lon0 + out[20] / lon_scale if moving else geo[7]
                _truth_out(out, (si, ci, so, co), c_rn_out, state_out, s, ai_deg, ao_deg, lon)
        true_dth[s, 0], true_dth[s, 1], true_dth[s, 2] = sw0, sw1, sw2
        true_dv[s, 0], true_dv[s, 1], true_dv[s, 2] = sf0, sf1, sf2
        # error model, noise, quantisation
        for i in range(3):
            mg = m_g[i, 0] * sw0 + m_g[i, 1] * sw1 + m_g[i, 2] * sw2 + drift[i] * dt
            ma = m_a[i, 0] * sf0 + m_a[i, 1] * sf1 + m_a[i, 2] * sf2 + bias[i] * dt
            if use_noise:
                mg += gm[i] * dt + noise_par[0] * z[s, i]
                ma += gm[3 + i] * dt + noise_par[1] * z[s, 3 + i]
                gm[i] = noise_par[2] * gm[i] + noise_par[3] * z[s, 6 + i]
                gm[3 + i] = noise_par[2] * gm[3 + i] + noise_par[4] * z[s, 9 + i]
            if quantum[0] > 0.0:
                acc = mg + resid[i]
                mg = math.floor(acc / quantum[0] + 0.5) * quantum[0]
                resid[i] = acc - mg
            if quantum[1] > 0.0:
                acc = ma + resid[3 + i]
                ma = math.floor(acc / quantum[1] + 0.5) * quantum[1]
                resid[3 + i] = acc - ma
            meas_dth[s, i] = mg
            meas_dv[s, i] = ma

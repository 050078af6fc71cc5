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


@njit(cache=True, nogil=True)
def gravity_nb(lat: float, h: float) -> float:
    """WGS-84 normal gravity, the same formula as bench.nav.earth.gravity."""
    s2 = math.sin(lat) ** 2
    g0 = _GE * (1.0 + _KS * s2) / math.sqrt(1.0 - _E2 * s2)
    hr = h / _A
    return g0 * (1.0 - 2.0 * hr * (1.0 + _F + _MR - 2.0 * _F * s2) + 3.0 * hr * hr)


@njit(cache=True, inline="always")
def _axis_state(seg: np.ndarray, j: int, t: float) -> tuple[float, float, float]:
    """(angle_deg reduced mod 360 at the segment start, unwrapped angle_deg, rate_deg_s);
    seg rows are (t0_s, angle0_deg, rate0_deg_s, accel_deg_s2, angle0_deg mod 360)."""
    tau = t - seg[j, 0]
    move = seg[j, 2] * tau + 0.5 * seg[j, 3] * tau * tau
    return seg[j, 4] + move, seg[j, 1] + move, seg[j, 2] + seg[j, 3] * tau


@njit(cache=True, inline="always")
def _eval(t, seg_i, ji, seg_o, jo, euler0, sway, has_sway, lever, vib, has_vib,
          lat0, lon0, h0, rm0, rn0, geo, want_c, w_out, f_out, c_rn, state):
    """Rates at time t into w_out, f_out; C_r^n into c_rn (if want_c); state = [inner_deg,
    outer_deg, vn, vu, ve, lat, lon, h]."""
    # base attitude and its rates
    h, p, r = euler0[0], euler0[1], euler0[2]
    hd = pd = rd = hdd = pdd = rdd = 0.0
    if has_sway:
        # sway rows: 0 roll, 1 pitch, 2 yaw; columns amplitude rad, omega rad/s, phase rad
        for k in range(3):
            arg = sway[k, 1] * t + sway[k, 2]
            sa, ca = math.sin(arg), math.cos(arg)
            x = sway[k, 0] * sa
            xd = sway[k, 0] * sway[k, 1] * ca
            xdd = -sway[k, 0] * sway[k, 1] * sway[k, 1] * sa
            if k == 0:
                r += x
                rd, rdd = xd, xdd
            elif k == 1:
                p += x
                pd, pdd = xd, xdd
            else:
                h += x
                hd, hdd = xd, xdd
    if has_sway:
        sh, ch = math.sin(h), math.cos(h)
        sp, cp = math.sin(p), math.cos(p)
        sr, cr = math.sin(r), math.cos(r)
    else:  # static base: trig of the fixed attitude, precomputed
        sh, ch, sp, cp, sr, cr = geo[0], geo[1], geo[2], geo[3], geo[4], geo[5]
    # C_b^n = R_y(-h) R_z(p) R_x(r)
    b00 = ch * cp
    b01 = -ch * sp * cr - sh * sr
    b02 = ch * sp * sr - sh * cr
    b10 = sp
    b11 = cp * cr
    b12 = -cp * sr
    b20 = sh * cp
    b21 = -sh * sp * cr + ch * sr
    b22 = sh * sp * sr + ch * cr
    wb0 = rd - hd * sp
    wb1 = -hd * cp * cr + pd * sr
    wb2 = hd * cp * sr + pd * cr
    # IMU position offset, velocity and acceleration in n
    pn0 = pn1 = pn2 = 0.0
    vn0 = vn1 = vn2 = 0.0
    an0 = an1 = an2 = 0.0
    if lever[0] != 0.0 or lever[1] != 0.0 or lever[2] != 0.0:
        l0, l1, l2 = lever[0], lever[1], lever[2]
        pn0 = b00 * l0 + b01 * l1 + b02 * l2
        pn1 = b10 * l0 + b11 * l1 + b12 * l2
        pn2 = b20 * l0 + b21 * l1 + b22 * l2
        if has_sway:
            wd0 = rdd - hdd * sp - hd * pd * cp
            wd1 = (-hdd * cp * cr + hd * pd * sp * cr + hd * cp * sr * rd + pdd * sr
                   + pd * cr * rd)
            wd2 = (hdd * cp * sr - hd * pd * sp * sr + hd * cp * cr * rd + pdd * cr
                   - pd * sr * rd)
            u0 = wb1 * l2 - wb2 * l1  # w x L
            u1 = wb2 * l0 - wb0 * l2
            u2 = wb0 * l1 - wb1 * l0
            e0 = wd1 * l2 - wd2 * l1 + wb1 * u2 - wb2 * u1  # wd x L + w x (w x L)
            e1 = wd2 * l0 - wd0 * l2 + wb2 * u0 - wb0 * u2
            e2 = wd0 * l1 - wd1 * l0 + wb0 * u1 - wb1 * u0
            vn0 = b00 * u0 + b01 * u1 + b02 * u2
            vn1 = b10 * u0 + b11 * u1 + b12 * u2
            vn2 = b20 * u0 + b21 * u1 + b22 * u2
            an0 = b00 * e0 + b01 * e1 + b02 * e2
            an1 = b10 * e0 + b11 * e1 + b12 * e2
            an2 = b20 * e0 + b21 * e1 + b22 * e2
    if has_vib:
        # vib rows: axis*ncomp + c; columns displacement amplitude m, omega rad/s, phase
        nc = vib.shape[0] // 3
        for ax in range(3):
            xp = xv = xa = 0.0
            for c in range(nc):
                row = ax * nc + c
                arg = vib[row, 1] * t + vib[row, 2]
                sa, ca = math.sin(arg), math.cos(arg)
                amp, om = vib[row, 0], vib[row, 1]
                xp += amp * sa
                xv += amp * om * ca
                xa -= amp * om * om * sa
            if ax == 0:
                pn0 += xp
                vn0 += xv
                an0 += xa
            elif ax == 1:
                pn1 += xp
                vn1 += xv
                an1 += xa
            else:
                pn2 += xp
                vn2 += xv
                an2 += xa
    if has_sway or has_vib:
        lat = lat0 + pn0 / (rm0 + h0)
        hgt = h0 + pn1
        lon = lon0 + pn2 / ((rn0 + h0) * math.cos(lat0))
        g = gravity_nb(lat, hgt)
        wie0, wie1 = _OMEGA * math.cos(lat), _OMEGA * math.sin(lat)
        wen0 = vn2 / (rn0 + hgt)
        wen1 = vn2 * math.tan(lat) / (rn0 + hgt)
        wen2 = -vn0 / (rm0 + hgt)
    else:  # the IMU does not move: position, gravity and Earth rate are constants
        lat, lon, hgt, g, wie0, wie1 = geo[6], geo[7], geo[8], geo[9], geo[10], geo[11]
        wen0 = wen1 = wen2 = 0.0
    # gimbal
    ai_mod, ai_deg, ri_deg = _axis_state(seg_i, ji, t)
    ao_mod, ao_deg, ro_deg = _axis_state(seg_o, jo, t)
    ti, to = ai_mod * _DEG, ao_mod * _DEG
    wi, wo = ri_deg * _DEG, ro_deg * _DEG
    si, ci = math.sin(ti), math.cos(ti)
    so, co = math.sin(to), math.cos(to)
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
    w_out[0] = ci * x0 - si * x2 + wo * ci
    w_out[1] = x1 + wi
    w_out[2] = si * x0 + ci * x2 + wo * si
    f_out[0] = ci * y0 - si * y2
    f_out[1] = y1
    f_out[2] = si * y0 + ci * y2
    if want_c:
        # C_r^n = C_b^n C_r^b, C_r^b = R_x(to) R_y(ti)
        g00, g01, g02 = ci, 0.0, si
        g10, g11, g12 = so * si, co, -so * ci
        g20, g21, g22 = -co * si, so, co * ci
        c_rn[0, 0] = b00 * g00 + b01 * g10 + b02 * g20
        c_rn[0, 1] = b00 * g01 + b01 * g11 + b02 * g21
        c_rn[0, 2] = b00 * g02 + b01 * g12 + b02 * g22
        c_rn[1, 0] = b10 * g00 + b11 * g10 + b12 * g20
        c_rn[1, 1] = b10 * g01 + b11 * g11 + b12 * g21
        c_rn[1, 2] = b10 * g02 + b11 * g12 + b12 * g22
        c_rn[2, 0] = b20 * g00 + b21 * g10 + b22 * g20
        c_rn[2, 1] = b20 * g01 + b21 * g11 + b22 * g21
        c_rn[2, 2] = b20 * g02 + b21 * g12 + b22 * g22
    state[0], state[1] = ai_deg, ao_deg
    state[2], state[3], state[4] = vn0, vn1, vn2
    state[5], state[6], state[7] = lat, lon, hgt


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
    """(w_ir^r, f^r, C_r^n, state) at one time t (for truth_now and tests)."""
    w = np.empty(3)
    f = np.empty(3)
    c = np.empty((3, 3))
    st = np.empty(8)
    ji = _advance(seg_i, 0, t)
    jo = _advance(seg_o, 0, t)
    _eval(t, seg_i, ji, seg_o, jo, euler0, sway, has_sway, lever, vib, has_vib,
          lat0, lon0, h0, rm0, rn0, geo, True, w, f, c, st)
    return w, f, c, st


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
    dt = 1.0 / rate_hz
    w = np.empty(3)
    f = np.empty(3)
    c = np.empty((3, 3))
    st = np.empty(8)
    bp = np.empty(64)
    ji = 0
    jo = 0
    use_noise = z.shape[0] > 0
    for s in range(n):
        k = k0 + s
        ta = k / rate_hz
        tb = (k + 1) / rate_hz
        ji = _advance(seg_i, ji, ta)
        jo = _advance(seg_o, jo, ta)
        # breakpoints strictly inside (ta, tb), sorted
        nb = 0
        bp[nb] = ta
        nb += 1
        nb = _collect(seg_i, ji, ta, tb, bp, nb)
        nb = _collect(seg_o, jo, ta, tb, bp, nb)
        bp[nb] = tb
        nb += 1
        for a in range(2, nb - 1):  # insertion sort of the interior points
            x = bp[a]
            b = a - 1
            while b >= 1 and bp[b] > x:
                bp[b + 1] = bp[b]
                b -= 1
            bp[b + 1] = x
        sw0 = sw1 = sw2 = 0.0
        sf0 = sf1 = sf2 = 0.0
        pi_ = ji
        po_ = jo
        for iv in range(nb - 1):
            u0, u1 = bp[iv], bp[iv + 1]
            if u1 <= u0:
                continue
            half = 0.5 * (u1 - u0)
            mid = 0.5 * (u0 + u1)
            pi_ = _advance(seg_i, pi_, mid)
            po_ = _advance(seg_o, po_, mid)
            for q in range(gl_x.shape[0]):
                _eval(mid + half * gl_x[q], seg_i, pi_, seg_o, po_, euler0, sway, has_sway,
                      lever, vib, has_vib, lat0, lon0, h0, rm0, rn0, geo, False, w, f, c, st)
                wq = half * gl_w[q]
                sw0 += wq * w[0]
                sw1 += wq * w[1]
                sw2 += wq * w[2]
                sf0 += wq * f[0]
                sf1 += wq * f[1]
                sf2 += wq * f[2]
        true_dth[s, 0], true_dth[s, 1], true_dth[s, 2] = sw0, sw1, sw2
        true_dv[s, 0], true_dv[s, 1], true_dv[s, 2] = sf0, sf1, sf2
        # truth at the end of the slot
        je_i = _advance(seg_i, pi_, tb)
        je_o = _advance(seg_o, po_, tb)
        _eval(tb, seg_i, je_i, seg_o, je_o, euler0, sway, has_sway, lever, vib, has_vib,
              lat0, lon0, h0, rm0, rn0, geo, True, w, f, c, st)
        for a in range(3):
            for b in range(3):
                c_rn_out[s, a, b] = c[a, b]
        for a in range(8):
            state_out[s, a] = st[a]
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

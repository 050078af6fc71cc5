"""The compiled inner loop of the simulated world (numba, cache=True).

For each sample slot [k/rate, (k+1)/rate] it integrates the true sensor-frame angular
rate w_ir^r and specific force f^r (``_world_motion``: the kinematics) by
Gauss-Legendre quadrature over the analytic motion, split at the gimbal profile
breakpoints, then applies the error model, noise and quantisation, and records the
truth at the end of the slot.

Evaluated with little trig: the sway and vibration sinusoids are phasors (cos, sin of
omega t + phase) at each slot start, turned by a fixed rotation per Gauss node and per
slot, and re-seeded from exact trig at every slot index divisible by SEED_EVERY (drift
< 1e-14; the values do not depend on how ``step`` is chunked). Slots split by a profile
breakpoint, and ``eval_at``, use exact trig at every node. No fastmath: the results must
be bit-reproducible.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from drivers.sim._world_motion import (
    SERIES_MAX_RAD,
    _advance,
    _attitude,
    _axis_trig,
    _collect,
    _core,
    _row,
    _seed,
    _site,
    _truth_out,
    gravity_nb,
)

__all__ = ["SEED_EVERY", "Base", "Outputs", "Quadrature", "Sensor", "Work", "eval_at",
           "gravity_nb", "run_world", "work_for"]

SEED_EVERY = 64      # slots between exact re-seeds of the phasors (bounds their drift)
MAX_SPLITS = 63      # sub-intervals of a slot: its breakpoints (at most 62 inside) + 1


class Quadrature(NamedTuple):
    """Gauss-Legendre nodes and weights on [-1, 1] (``World.gauss_legendre``)."""

    x: np.ndarray        # (nq,)
    w: np.ndarray        # (nq,)


class Base(NamedTuple):
    """The base the table stands on and the site: everything that moves the IMU besides
    the gimbals."""

    euler0: np.ndarray   # (3,) heading, pitch, roll of the base, rad
    sway: np.ndarray     # (3, 3) rows roll, pitch, yaw: amplitude rad, omega rad/s, phase
    has_sway: bool
    lever: np.ndarray    # (3,) lever arm of the IMU in the base frame, m
    vib: np.ndarray      # (3 nc, 3) rows x.., y.., z..: amplitude m, omega rad/s, phase
    has_vib: bool
    lat0: float          # rad
    lon0: float          # rad
    h0: float            # m
    rm0: float           # meridian radius of curvature at lat0, m
    rn0: float           # prime-vertical radius of curvature at lat0, m
    geo: np.ndarray      # (12,) World._static_constants: for a base that does not move


class Sensor(NamedTuple):
    """The sensor model: errors, noise and quantisation. ``gm`` and ``resid`` are the
    model's state, updated in place."""

    m_g: np.ndarray      # (3, 3) gyro scale factor and misalignment: I + dK + dG
    m_a: np.ndarray      # (3, 3) the accelerometers'
    drift: np.ndarray    # (3,) rad/s
    bias: np.ndarray     # (3,) m/s^2
    noise_par: np.ndarray  # (5,) arw per sample rad, vrw per sample m/s, gm_phi,
    #                        gm_q_gyro rad/s, gm_q_accel m/s^2
    gm: np.ndarray       # (6,) the Gauss-Markov gyro and accelerometer biases
    quantum: np.ndarray  # (2,) gyro rad, accelerometer m/s (0: not quantised)
    resid: np.ndarray    # (6,) the quantisation remainders


class Outputs(NamedTuple):
    """What the kernel fills for n slots."""

    true_dth: np.ndarray  # (n, 3) exact integrals of w_ir^r, rad
    true_dv: np.ndarray   # (n, 3) exact integrals of f^r, m/s
    meas_dth: np.ndarray  # (n, 3) measured
    meas_dv: np.ndarray   # (n, 3)
    c_rn: np.ndarray      # (n, 3, 3) C_r^n at the slot end
    state: np.ndarray     # (8, n) inner_deg, outer_deg, vn, vu, ve, lat, lon, h


class Work(NamedTuple):
    """The base's sinusoids as the kernel uses them, and its scratch arrays: made in
    Python once per world (``work_for``), since numba's array allocations would add
    their own compiles to a first run."""

    par: np.ndarray      # (nj, 5) omega rad/s, phase rad, amp, amp omega, -amp omega^2
    amp: np.ndarray      # (3, nj) par's columns 2-4, each contiguous
    nsw: int             # sway rows first (3, or 0 for no sway)
    nc: int              # vibration components per axis
    small: bool          # every sway amplitude within SERIES_MAX_RAD
    rc: np.ndarray       # (nq + 1, nj) cos, sin of omega over slot start -> node q
    rs: np.ndarray       #   (row nq: the whole slot)
    phasor: np.ndarray   # (4, nj) cos, sin at the slot start; cos, sin at a node
    node_f: np.ndarray   # (2, MAX_SPLITS nq + 1) node time s, weight s
    node_i: np.ndarray   # (3, MAX_SPLITS nq + 1) inner, outer segment; phasor row
    bp: np.ndarray       # (MAX_SPLITS + 1,) the slot's breakpoints
    v: np.ndarray        # (9,) vibration displacement, velocity, acceleration in n
    memo: np.ndarray     # (3, 21) a resting pair's node values: rates; truth; gimbal


def work_for(base: Base, quad: Quadrature, rate_hz: float) -> Work:
    """The ``Work`` of ``base`` for slots of 1/``rate_hz`` s and nodes ``quad``: the
    base's sway roll, pitch, yaw rows (if swaying), then its vibration rows axis*nc + c."""
    nsw = 3 if base.has_sway else 0
    nc = base.vib.shape[0] // 3 if base.has_vib else 0
    src = np.concatenate([base.sway[:nsw], base.vib[:3 * nc]]).reshape(-1, 3)
    amp, om = src[:, 0], src[:, 1]
    par = np.ascontiguousarray(np.column_stack([om, src[:, 2], amp, amp * om, -amp * om * om]))
    small = bool(np.all(np.abs(amp[:nsw]) <= SERIES_MAX_RAD))
    dt = 1.0 / rate_hz
    nq, nj = quad.x.shape[0], par.shape[0]
    rc, rs = np.empty((nq + 1, nj)), np.empty((nq + 1, nj))
    for q in range(nq + 1):
        frac = 0.5 * (1.0 + quad.x[q]) if q < nq else 1.0
        for j in range(nj):
            rc[q, j], rs[q, j] = math.cos(par[j, 0] * frac * dt), math.sin(par[j, 0] * frac * dt)
    mx = MAX_SPLITS * nq + 1
    return Work(par, np.ascontiguousarray(par[:, 2:5].T), nsw, nc, small, rc, rs,
                np.empty((4, nj)), np.empty((2, mx)), np.empty((3, mx), np.int64),
                np.empty(MAX_SPLITS + 1), np.empty(9), np.empty((3, 21)))


def eval_at(t: float, seg_i: np.ndarray, seg_o: np.ndarray, base: Base
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(w_ir^r, f^r, C_r^n, state) at one time t, exact trig (for truth_at and tests);
    state = [inner_deg, outer_deg, vn, vu, ve, lat, lon, h]. The kernel's own code path
    with one node at t (Python around the one compiled kernel: no second compile)."""
    z3, e3 = np.zeros((3, 3)), np.zeros(3)
    out = Outputs(np.empty((1, 3)), np.empty((1, 3)), np.empty((1, 3)), np.empty((1, 3)),
                  np.empty((1, 3, 3)), np.empty((8, 1)))
    sensor = Sensor(z3, z3, e3, e3, np.zeros(5), np.zeros(6), np.zeros(2), np.zeros(6))
    quad = Quadrature(np.zeros(1), np.zeros(1))
    _run(0, 1, 1.0, quad, seg_i, seg_o, base, sensor, np.zeros((0, 12)), out,
         work_for(base, quad, 1.0), float(t))
    return out.true_dth[0], out.true_dv[0], out.c_rn[0], out.state[:, 0]


def run_world(k0: int, n: int, rate_hz: float, quad: Quadrature, seg_i: np.ndarray,
              seg_o: np.ndarray, base: Base, sensor: Sensor, z: np.ndarray,
              out: Outputs, work: Work) -> None:
    """Fill ``out`` (n slots) for sample slots k0 .. k0+n-1 of the gimbal segments
    ``seg_i``/``seg_o`` (``World._kernel_segments``); z: (n, 12) standard normals, or
    (0, 12) for no noise; ``work``: ``work_for(base, quad, rate_hz)``, used by one call
    at a time. A plain call of the compiled ``_run``: a compiled wrapper would be
    compiled (and optimised with ``_run`` linked in) once more on a fresh cache."""
    _run(k0, n, rate_hz, quad, seg_i, seg_o, base, sensor, z, out, work, math.nan)


@njit(cache=True, nogil=True)
def _run(k0, n, rate_hz, quad, seg_i, seg_o, base, sensor, z, out, work, t_at):
    """run_world; with t_at not NaN (eval_at): one slot of one exact node at t_at, its
    rates as the increments (weight 1), and the truth there."""
    gl_x, gl_w = quad
    euler0, sway, has_sway, lever, vib, has_vib, lat0, lon0, h0, rm0, rn0, geo = base
    m_g, m_a, drift, bias, noise_par, gm, quantum, resid = sensor
    true_dth, true_dv, meas_dth, meas_dv, c_rn_out, state_out = out
    dt = 1.0 / rate_hz
    nq = gl_x.shape[0]
    moving = has_sway or has_vib
    lev = (lever[0], lever[1], lever[2])
    e0 = (euler0[0], euler0[1], euler0[2])
    site = _site(lat0, h0, rm0, rn0, geo)
    lon_scale = (rn0 + h0) * math.cos(lat0)
    trig0 = (geo[0], geo[1], geo[2], geo[3], geo[4], geo[5])
    par, amp, nsw, nc, small, rc, rs, phasor, node_f, node_i, bp, v, memo = work
    nj = par.shape[0]
    a0, a1, a2 = amp[0], amp[1], amp[2]  # x, xd, xdd amplitudes
    pc, ps, ca, sa = phasor[0], phasor[1], phasor[2], phasor[3]  # slot start; a node
    nt, nw = node_f[0], node_f[1]  # node time s, weight s
    nsi, nso, nrow = node_i[0], node_i[1], node_i[2]  # segments; phasor row (-1: exact)
    ji = jo = cur_i = cur_o = np.int64(0)  # int64 from the start: one helper signature
    row_i, row_o = _row(seg_i, 0), _row(seg_o, 0)
    cache_i = cache_o = (np.int64(-1), 0.0, 1.0)
    use_noise = z.shape[0] > 0
    # A still base with both gimbals resting: every node of a segment pair gives the
    # same motion, so the first node's values (rates, and the truth) are kept for the
    # next nodes and slots of that pair; the same numbers as evaluating each node.
    # In arrays, not tuples: 33 more values carried through the loop would lengthen
    # its compile.
    memo_i = memo_o = np.int64(-1)
    memo_w, memo_t, memo_g = memo[0], memo[1], memo[2]  # rates; truth; its gimbal
    have_w = have_t = False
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
        nb = _collect(seg_o, jo, ta, tb, bp, _collect(seg_i, ji, ta, tb, bp, np.int64(1)))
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
            nsi[0] = nsi[1] = _advance(seg_i, np.int64(0), t_at)
            nso[0] = nso[1] = _advance(seg_o, np.int64(0), t_at)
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
            rates = m < nn - 1
            rest = (not moving and row_i[2] == 0.0 and row_i[3] == 0.0 and row_o[2] == 0.0
                    and row_o[3] == 0.0)
            if rest and (memo_i != cur_i or memo_o != cur_o):
                memo_i, memo_o, have_w, have_t = cur_i, cur_o, False, False
            if rest and rates and have_w:
                wq = nw[m]
                sw0, sw1, sw2 = sw0 + wq * memo_w[0], sw1 + wq * memo_w[1], sw2 + wq * memo_w[2]
                sf0, sf1, sf2 = sf0 + wq * memo_w[3], sf1 + wq * memo_w[4], sf2 + wq * memo_w[5]
                continue
            if rest and not rates and have_t:
                _truth_out(memo_t, memo_g, c_rn_out, state_out, s, memo_g[4], memo_g[5],
                           geo[7])
                continue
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
                                                   a0[0] * sa[0], e0, trig0,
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
                        site, q < 0, (si, ci, so, co, wi, wo), rates)
            if rest and rates:
                for j in range(6):
                    memo_w[j] = out[j]
                have_w = True
            elif rest:
                for j in range(21):
                    memo_t[j] = out[j]
                memo_g[0], memo_g[1], memo_g[2], memo_g[3] = si, ci, so, co
                memo_g[4], memo_g[5] = ai_deg, ao_deg
                have_t = True
            if rates:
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

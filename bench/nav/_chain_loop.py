"""Compiled (numba) inner loop of the self-calibration / alignment chain.

One loop does, per sample: compensate the raw increments with the current error
estimate (the exact inverse of the conventions.md model), advance the strapdown state
with ``_loop.nav_step`` and accumulate the integrals the error model needs over a filter
step (sum of C_r^n W(dtheta), sum of C_r^n W(dv), sum of C_r^n, velocity increment in n).
Every ``step_n`` samples it propagates the covariance with the transition matrix of
that step; every ``meas_every`` steps it makes the zero-velocity update (Joseph form,
sequential scalar updates) and feeds the estimate back (state reset to zero).

States live in the 30-state superset layout of ``bench/nav/error_model.py`` (phi 0-2,
dV 3-5, position 6-8 (dLat, dh, dLon), accel bias 9-11, gyro drift 12-14, gyro scale
factor 15-17, gyro misalignment 18-23 (xy, xz, yx, yz, zx, zy), accel scale factor
24-26, accel misalignment 27-29 (yx, zx, zy)), extended by shaping states: 30-32 the
base (sway) velocity of the IMU in n, which the zero-velocity measurement sees beside
dV (z = dV + v_base), 33-35 the base displacement, 36-38 and 39-41 the Gauss-Markov
parts of the accel bias and gyro drift (states 9-14 are then the whole bias, constant
plus Gauss-Markov part). Their dynamics are the constant matrix ``f_ext`` (built by
procedures/chain_filter.py), added to F; their estimate (not fed back into the
navigation) follows it between updates. A filter carries the subset ``idx``. States flagged
in ``consider`` (Schmidt "consider" states) keep their covariance and correlations but
get no gain: the baseline carries the uncalibrated scale factors and misalignments this
way, and the fine alignment after a calibration the calibrated ones (their residual), so
the attitude 1-sigma includes what they do to it.
The covariance is kept in scaled units (``scale``: arcsec, mm/s, ug, deg/h, ppm, ...)
so that its entries are of order one.

Reverse mode (method.md step 2): the caller passes the samples already in reverse
order; the loop negates the compensated gyro increments and Earth rate, so the reverse
pass is the forward mechanization of the time-reversed motion. Its velocity state is
the negated velocity and its drift state the negated drift: the loop feeds the drift
back with that sign. When it turns around, the caller keeps the estimate and starts the
forward pass's covariance from the prior again (the same samples are not counted twice).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from bench.nav._chain_f import (
    N_SUPER,
    accumulate_mean,
    build_f,
    dcm_rows,
    propagate_covariance,
)
from bench.nav._loop import correct_attitude, gravity_nb, nav_step

# where the error model keeps the scale factors and misalignments, and the (row, column) of
# each misalignment in I + dK + dM (conventions.md; tests/test_kalman.py checks them against
# bench/nav/error_model.py)
GYRO_SF_AT, GYRO_MIS_AT, ACCEL_SF_AT, ACCEL_MIS_AT = 15, 18, 24, 27
GYRO_MIS_IJ = ((0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1))   # xy, xz, yx, yz, zx, zy
ACCEL_MIS_IJ = ((1, 0), (2, 0), (2, 1))                          # yx, zx, zy
# the shaping states beyond the error model: base velocity and displacement (n, u, e),
# and the Gauss-Markov parts of the accel bias and gyro drift (x, y, z)
BASE_VEL, BASE_POS, ACCEL_GM, GYRO_GM = 30, 33, 36, 39
N_EXT = 42
# status codes returned by chain_loop
OK = 0
NOT_POSITIVE = 1   # a covariance diagonal <= 0 or not finite
INNOVATION = 2     # an innovation beyond the gate


@njit(cache=True, nogil=True, inline="always")
def _sensor_inverse(est: np.ndarray, sf_at: int, mis_at: int, mis_ij: tuple,
                    comp: np.ndarray, at: int) -> None:
    """comp[at:at + 9] = inv(I + dK + dM), row-major, of one sensor triad from the
    estimate: the scale factors at est[sf_at:sf_at + 3], the misalignments from
    est[mis_at] on, at the (row, column) pairs ``mis_ij``. The 3x3 inverse by its
    adjugate, in place: no array made, no LAPACK call to compile on a first run."""
    for k in range(9):
        comp[at + k] = 0.0
    for i in range(3):
        comp[at + 4 * i] = 1.0 + est[sf_at + i]
    for k in range(len(mis_ij)):
        i, j = mis_ij[k]
        comp[at + 3 * i + j] += est[mis_at + k]
    a, b, c = comp[at], comp[at + 1], comp[at + 2]
    d, e, f = comp[at + 3], comp[at + 4], comp[at + 5]
    g, h, i_ = comp[at + 6], comp[at + 7], comp[at + 8]
    c00, c01, c02 = e * i_ - f * h, f * g - d * i_, d * h - e * g  # cofactors, row 0
    det = a * c00 + b * c01 + c * c02
    comp[at], comp[at + 1], comp[at + 2] = c00 / det, (c * h - b * i_) / det, (b * f - c * e) / det
    comp[at + 3], comp[at + 4], comp[at + 5] = (c01 / det, (a * i_ - c * g) / det,
                                                (c * d - a * f) / det)
    comp[at + 6], comp[at + 7], comp[at + 8] = (c02 / det, (b * g - a * h) / det,
                                                (a * e - b * d) / det)


@njit(cache=True, nogil=True)
def _comp_matrices(est: np.ndarray, comp: np.ndarray) -> None:
    """comp[0:9] = inv(I + dK_G + dG), comp[9:18] = inv(I + dK_A + dA), row-major."""
    _sensor_inverse(est, GYRO_SF_AT, GYRO_MIS_AT, GYRO_MIS_IJ, comp, 0)
    _sensor_inverse(est, ACCEL_SF_AT, ACCEL_MIS_AT, ACCEL_MIS_IJ, comp, 9)


@njit(cache=True, nogil=True)
def update_compensation(est: np.ndarray, comp: np.ndarray) -> None:
    """Recompute the compensation matrices from the estimate (after a feedback)."""
    _comp_matrices(est, comp)


def nonzeros(m: np.ndarray) -> np.ndarray:
    """(k, 2) int64: the (row, column) of each nonzero of ``m``, row by row (a filter's
    constant shaping dynamics, found once, not at every step)."""
    return np.argwhere(m != 0.0).astype(np.int64)


@njit(cache=True, nogil=True)
def scaled_ft(f30: np.ndarray, idx: np.ndarray, scale: np.ndarray, f_ext: np.ndarray,
              ext_nz: np.ndarray, t_s: float) -> np.ndarray:
    """F t of the carried states ``idx`` in the covariance's scaled units: the error
    model's F (``f30``, SI) and the shaping dynamics ``f_ext`` (already scaled; its
    nonzeros at ``ext_nz``)."""
    n = idx.shape[0]
    ft = np.zeros((n, n))
    for k in range(ext_nz.shape[0]):
        a, b = ext_nz[k, 0], ext_nz[k, 1]
        ft[a, b] = f_ext[a, b] * t_s
    for a in range(n):
        ia = idx[a]
        if ia >= N_SUPER:
            continue
        row_has_dynamics = False  # most rows of F have none
        for c in range(N_SUPER):
            if f30[ia, c] != 0.0:
                row_has_dynamics = True
                break
        if not row_has_dynamics:
            continue
        for b in range(n):
            ib = idx[b]
            if ib < N_SUPER and f30[ia, ib] != 0.0:
                ft[a, b] += f30[ia, ib] * scale[ib] / scale[ia] * t_s
    return ft


@njit(cache=True, nogil=True)
def _propagate(p: np.ndarray, s: np.ndarray, est: np.ndarray, acc: np.ndarray, t_s: float,
               earth_sign: float, idx: np.ndarray, scale: np.ndarray,
               q: np.ndarray, f_ext: np.ndarray, ext_nz: np.ndarray) -> None:
    """Covariance and shaping-state estimate one filter step (``t_s``) ahead."""
    n = idx.shape[0]
    ft = scaled_ft(build_f(s, acc, t_s, earth_sign), idx, scale, f_ext, ext_nz, t_s)
    propagate_covariance(p, ft, q, t_s)
    # the shaping states' estimate follows their own dynamics (second order in t_s):
    # e + F_ext e t + F_ext (F_ext e t) t / 2 over the nonzeros of F_ext; it has columns
    # only for them, so the other estimates are left exactly as they are
    e = np.empty(n)
    for b in range(n):
        e[b] = est[idx[b]] / scale[idx[b]]
    d1, d2 = np.zeros(n), np.zeros(n)
    for k in range(ext_nz.shape[0]):
        a, b = ext_nz[k, 0], ext_nz[k, 1]
        d1[a] += f_ext[a, b] * e[b]
    for a in range(n):
        d1[a] *= t_s
    for k in range(ext_nz.shape[0]):
        a, b = ext_nz[k, 0], ext_nz[k, 1]
        d2[a] += f_ext[a, b] * d1[b]
    for a in range(n):
        d = d1[a] + 0.5 * (d2[a] * t_s)
        if d != 0.0:
            est[idx[a]] += d * scale[idx[a]]


@njit(cache=True, nogil=True)
def _update(p: np.ndarray, s: np.ndarray, est: np.ndarray, comp: np.ndarray,
            idx: np.ndarray, scale: np.ndarray, r_var: float, gate: float,
            drift_sign: float, innov: np.ndarray, consider: np.ndarray) -> int:
    """Zero-velocity update (scaled), Joseph form, then feedback. Returns status.

    Component i measures z_i = v_i - est_base_i = dV_i (+ the base-velocity error when the
    filter carries it): h = e_dV (+ e_base). Gains of consider states are zeroed; the
    Joseph form below is valid for any gain.
    """
    n = idx.shape[0]
    x = np.zeros(n)
    ph, k = np.empty(n), np.empty(n)  # P h, and the gain
    for comp_i in range(3):
        j = -1
        jb = -1
        for a in range(n):
            if idx[a] == 3 + comp_i:
                j = a
            elif idx[a] == BASE_VEL + comp_i:
                jb = a
        if j < 0:
            continue
        for a in range(n):
            ph[a] = p[a, j] + p[a, jb] if jb >= 0 else p[a, j]
        z = (s[4 + comp_i] - est[BASE_VEL + comp_i]) / scale[3 + comp_i] - x[j]
        if jb >= 0:
            z -= x[jb]
            sv = p[j, j] + 2.0 * p[j, jb] + p[jb, jb] + r_var
        else:
            sv = p[j, j] + r_var
        if not (sv > 0.0) or not math.isfinite(sv):
            return NOT_POSITIVE
        innov[comp_i] = z / math.sqrt(sv)
        if abs(z) > gate * math.sqrt(sv):
            return INNOVATION
        for a in range(n):
            k[a] = 0.0 if consider[a] else ph[a] / sv
            x[a] += k[a] * z
        # Joseph form: (I - k h^T) P (I - k h^T)^T + k r k^T with P h = ph, h^T P h + r = sv
        for a in range(n):
            for b in range(n):
                p[a, b] = p[a, b] - k[a] * ph[b] - ph[a] * k[b] + k[a] * k[b] * sv
    for a in range(n):
        if not (p[a, a] > 0.0) or not math.isfinite(p[a, a]):
            return NOT_POSITIVE
    # feedback
    for a in range(n):
        i = idx[a]
        v = x[a] * scale[i]
        if i < 3:
            continue
        if i < 6:
            s[4 + i - 3] -= v
        elif i == 6:
            s[7] -= v
        elif i == 7:
            s[9] -= v
        elif i == 8:
            s[8] -= v
        elif 12 <= i < 15 or GYRO_GM <= i < GYRO_GM + 3:
            est[i] += drift_sign * v
        else:
            est[i] += v
    # attitude: C_true = (I + [phi x]) C_est
    px = py = pz = 0.0
    for a in range(n):
        if idx[a] == 0:
            px = x[a] * scale[0]
        elif idx[a] == 1:
            py = x[a] * scale[1]
        elif idx[a] == 2:
            pz = x[a] * scale[2]
    if px != 0.0 or py != 0.0 or pz != 0.0:
        correct_attitude(s, px, py, pz)
    _comp_matrices(est, comp)
    return OK


class FilterModel(NamedTuple):
    """The filter a loop runs: its states, their units, noise, cadence and gate."""

    idx: np.ndarray        # (n,) the states carried, in the 42-state layout
    scale: np.ndarray      # (42,) the unit of each state in the covariance
    q: np.ndarray          # (n, n) process noise PSD of the carried states, units^2 / s
    step_n: int            # samples per filter step (one propagation)
    meas_every: int        # filter steps per zero-velocity update
    r_var: float           # zero-velocity measurement variance, scaled
    gate: float            # innovation gate, in sigmas
    consider: np.ndarray   # (n,) bool: consider states (covariance kept, no gain)
    f_ext: np.ndarray      # (n, n) the shaping states' dynamics (columns), scaled, 1/s
    ext_nz: np.ndarray     # (k, 2) int: the (row, column) of f_ext's nonzeros (nonzeros)


@njit(cache=True, nogil=True)
def end_of_step(p: np.ndarray, s: np.ndarray, est: np.ndarray, comp: np.ndarray,
                acc: np.ndarray, counters: np.ndarray, dt: float, sign: float,
                model: FilterModel, innov: np.ndarray) -> int:
    """At the end of a filter step (``counters[0]`` samples accumulated in ``acc``):
    propagate the covariance over it, and every ``meas_every`` steps (``counters[1]``)
    make the zero-velocity update. Returns OK or the update's status. Called once a step,
    not per sample: a call costs the reference counts of its arrays."""
    _propagate(p, s, est, acc, counters[0] * dt, sign, model.idx, model.scale, model.q,
               model.f_ext, model.ext_nz)
    acc[:, :] = 0.0
    counters[0] = 0
    counters[1] += 1
    if counters[1] < model.meas_every:
        return OK
    counters[1] = 0
    return _update(p, s, est, comp, model.idx, model.scale, model.r_var, model.gate, sign,
                   innov, model.consider)


class PassArrays(NamedTuple):
    """What one pass of the loop updates in place."""

    s: np.ndarray          # (10,) the navigation state (quaternion, velocity, position)
    prev: np.ndarray       # (6,) the previous sample's compensated increments
    est: np.ndarray        # (42,) the error estimate fed back (layout: error_model)
    comp: np.ndarray       # (18,) compensation matrices of gyros and accelerometers
    p: np.ndarray          # (n, n) covariance of the carried states, scaled
    acc: np.ndarray        # (3, 19) the filter step's accumulated transition terms
    counters: np.ndarray   # (2,) int: samples in this step, steps since the last update
    innov: np.ndarray      # (3,) the last normalised zero-velocity innovations


@njit(cache=True, nogil=True)
def chain_loop(arrays: PassArrays, dtheta: np.ndarray, dv: np.ndarray, dt: float,
               reverse: bool, model: FilterModel) -> int:
    """Process samples in the given order (already reversed for the reverse pass).

    ``counters[0]``: samples in the current filter step, ``counters[1]``: filter steps
    since the last update. Returns OK or a status code (the caller raises).
    """
    s, prev, est, comp, p, acc, counters, innov = arrays
    step_n = model.step_n
    sign = -1.0 if reverse else 1.0
    n = dtheta.shape[0]
    for k in range(n):
        rg0 = dtheta[k, 0] - est[12] * dt
        rg1 = dtheta[k, 1] - est[13] * dt
        rg2 = dtheta[k, 2] - est[14] * dt
        ra0 = dv[k, 0] - est[9] * dt
        ra1 = dv[k, 1] - est[10] * dt
        ra2 = dv[k, 2] - est[11] * dt
        gx = sign * (comp[0] * rg0 + comp[1] * rg1 + comp[2] * rg2)
        gy = sign * (comp[3] * rg0 + comp[4] * rg1 + comp[5] * rg2)
        gz = sign * (comp[6] * rg0 + comp[7] * rg1 + comp[8] * rg2)
        ax = comp[9] * ra0 + comp[10] * ra1 + comp[11] * ra2
        ay = comp[12] * ra0 + comp[13] * ra1 + comp[14] * ra2
        az = comp[15] * ra0 + comp[16] * ra1 + comp[17] * ra2
        # third-order rotation term, exact for a steady turn under constant f^n:
        # dv_r = dv + dth x dv / 2 + dth x (dth x dv) / 12 (the first two in nav_step)
        cx = gy * az - gz * ay
        cy = gz * ax - gx * az
        cz = gx * ay - gy * ax
        bx = ax + (gy * cz - gz * cy) / 12.0
        by = ay + (gz * cx - gx * cz) / 12.0
        bz = az + (gx * cy - gy * cx) / 12.0
        c0 = dcm_rows(s)
        v0, v1, v2 = s[4], s[5], s[6]
        nav_step(s, gx, gy, gz, bx, by, bz, prev[0], prev[1], prev[2], prev[3], prev[4],
                 prev[5], dt, sign, False, True, False)
        prev[0], prev[1], prev[2] = gx, gy, gz
        prev[3], prev[4], prev[5] = bx, by, bz
        accumulate_mean(acc, c0, dcm_rows(s), gx, gy, gz, ax, ay, az, dt)
        # specific-force increment in n: dv_n minus the gravity and Coriolis parts
        g = gravity_nb(s[7], s[9])
        acc[0, 18] += s[4] - v0
        acc[1, 18] += s[5] - v1 + g * dt
        acc[2, 18] += s[6] - v2
        counters[0] += 1
        if counters[0] >= step_n:
            status = end_of_step(p, s, est, comp, acc, counters, dt, sign, model, innov)
            if status != OK:
                return status
    return OK

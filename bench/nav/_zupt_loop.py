"""Compiled (numba) loop of the zero-velocity filter (bench/nav/zupt_filter.py).

Per sample: the strapdown step (``_loop.nav_step``, raw increments, vertical channel
free) and the integrals the error model needs over a filter step (``_chain_loop``'s
``_accumulate``). Every ``step_n`` samples: the covariance is propagated with the
second-order transition of the step-averaged model (``_chain_loop.build_f``, 30 states)
extended by the filter's Gauss-Markov states, and at the flagged steps the velocity is
compared with zero (Joseph form), the navigation states fed back and reset.

Filter states (SI): the 30 of bench/nav/error_model.py, then the states of ``gm_of``:
``gm_of[a] = i`` (9..14) makes state a a first-order Gauss-Markov process with time
constant ``tau_s`` that enters the dynamics as constant i does; -1 elsewhere.

Truth-model covariance analysis (``observe``): beside the filter, the joint covariance
``c`` of [truth (36): the 30 states with constant sensor errors, then the true
Gauss-Markov accelerometer bias (30-32) and gyro drift (33-35) with ``tau_true_s``;
filter estimate (n)] is propagated through the same steps, gains and resets, with the
true velocity measurement noise ``r_true_var``. It gives the true error covariance of
the filter's estimates under the truth model whatever the filter assumes (Maybeck,
"Stochastic Models, Estimation and Control", vol. 1, ch. 6).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from bench.nav._chain_f import accumulate_mean, build_f, dcm_rows, propagate_covariance
from bench.nav._loop import correct_attitude, gravity_nb, nav_step

N_TRUTH = 36
OK = 0
NOT_POSITIVE = 1


# Block copies written out: numba's array-into-slice assignment brings in its
# shape-mismatch message, several seconds of compile for a loop that never needs it.
@njit(cache=True, nogil=True, inline="always")
def _put(dst: np.ndarray, r0: int, c0: int, src: np.ndarray) -> None:
    """``dst[r0:, c0:][:rows, :cols] = src``."""
    for i in range(src.shape[0]):
        for j in range(src.shape[1]):
            dst[r0 + i, c0 + j] = src[i, j]


@njit(cache=True, nogil=True, inline="always")
def _add_scaled(dst: np.ndarray, r0: int, c0: int, scale: float, src: np.ndarray) -> None:
    """``dst[r0:, c0:][:rows, :cols] += scale * src``."""
    for i in range(src.shape[0]):
        for j in range(src.shape[1]):
            dst[r0 + i, c0 + j] += scale * src[i, j]


@njit(cache=True, nogil=True, inline="always")
def _symmetric_into(dst: np.ndarray, a: np.ndarray) -> None:
    """``dst[:, :] = 0.5 * (a + a.T)``."""
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            dst[i, j] = 0.5 * (a[i, j] + a[j, i])


@njit(cache=True, nogil=True)
def _gain(sv: np.ndarray, ph: np.ndarray) -> np.ndarray:
    """K = ph sv^-1 for the symmetric innovation covariance ``sv`` (k x k, small): Gauss
    elimination with partial pivoting on sv K^T = ph^T, written out (numpy.linalg.solve
    compiles the same with several seconds of shape checks around LAPACK)."""
    k, n = sv.shape[0], ph.shape[0]
    a = sv.copy()
    b = ph.T.copy()
    for col in range(k):
        piv = col
        for r in range(col + 1, k):
            if abs(a[r, col]) > abs(a[piv, col]):
                piv = r
        if piv != col:
            for j in range(k):
                a[col, j], a[piv, j] = a[piv, j], a[col, j]
            for j in range(n):
                b[col, j], b[piv, j] = b[piv, j], b[col, j]
        for r in range(col + 1, k):
            f = a[r, col] / a[col, col]
            for j in range(col, k):
                a[r, j] -= f * a[col, j]
            for j in range(n):
                b[r, j] -= f * b[col, j]
    gain = np.empty((n, k))
    for col in range(k - 1, -1, -1):
        for j in range(n):
            v = b[col, j]
            for r in range(col + 1, k):
                v -= a[col, r] * gain[j, r]
            gain[j, col] = v / a[col, col]
    return gain



@njit(cache=True, nogil=True)
def _extend(f30: np.ndarray, n: int, gm_of: np.ndarray, tau_s: float) -> np.ndarray:
    f = np.zeros((n, n))
    _put(f, 0, 0, f30)
    for a in range(30, n):
        i = gm_of[a]
        for r in range(30):
            f[r, a] = f30[r, i]
        f[a, a] = -1.0 / tau_s
    return f


@njit(cache=True, nogil=True)
def _transition(ft: np.ndarray) -> np.ndarray:
    """Phi = I + F t + (F t)^2 / 2 from ``ft`` = F t."""
    return np.eye(ft.shape[0]) + ft + 0.5 * (ft @ ft)


@njit(cache=True, nogil=True)
def _feedback(s: np.ndarray, x: np.ndarray) -> None:
    """C_true = (I + [phi x]) C_est as a quaternion, then velocity and position."""
    correct_attitude(s, x[0], x[1], x[2])
    s[4] -= x[3]
    s[5] -= x[4]
    s[6] -= x[5]
    s[7] -= x[6]
    s[9] -= x[7]
    s[8] -= x[8]
    for i in range(9):
        x[i] = 0.0


@njit(cache=True, nogil=True)
def _observe_step(c: np.ndarray, a_t: np.ndarray, phi: np.ndarray, q_true: np.ndarray,
                  t_s: float) -> None:
    m = a_t.shape[0]
    big = np.zeros(c.shape)
    _put(big, 0, 0, a_t)
    _put(big, m, m, phi)
    cn = big @ c @ big.T
    for i in range(m):
        cn[i, i] += q_true[i] * t_s
    _symmetric_into(c, cn)


@njit(cache=True, nogil=True)
def _observe_update(c: np.ndarray, gain: np.ndarray, r_true_var: float) -> None:
    """x_hat += K (dV_true + v - dV_hat), then the navigation reset."""
    m = N_TRUTH
    n = gain.shape[0]
    big = np.eye(m + n)
    for a in range(n):
        for j in range(3):
            big[m + a, 3 + j] += gain[a, j]
            big[m + a, m + 3 + j] -= gain[a, j]
    cn = big @ c @ big.T
    _add_scaled(cn, m, m, r_true_var, gain @ gain.T)
    reset = np.eye(m + n)
    for i in range(9):
        reset[i, m + i] = -1.0
        reset[m + i, m + i] = 0.0
    cn = reset @ cn @ reset.T
    _symmetric_into(c, cn)


class ZuptModel(NamedTuple):
    """The filter: its cadence, its updates, its Gauss-Markov states and noise (SI)."""

    step_n: int            # samples per filter step
    flags: np.ndarray      # (steps,) bool: a zero-velocity update at the end of that step
    gm_of: np.ndarray      # (n,) int64: the constant a Gauss-Markov state enters as, else -1
    tau_s: float           # the time constant of the Gauss-Markov states
    q: np.ndarray          # (n,) process noise PSD
    r_var: float           # zero-velocity measurement variance, (m/s)^2


class TruthModel(NamedTuple):
    """The truth-model covariance analysis run beside the filter when ``observe``."""

    observe: bool
    c: np.ndarray          # joint covariance [truth (N_TRUTH), estimate (n)], in place
    q_true: np.ndarray     # (N_TRUTH,) the true process noise PSD
    tau_s: float           # the true Gauss-Markov time constant
    r_var: float           # the true measurement variance, (m/s)^2


@njit(cache=True, nogil=True)
def zupt_loop(s: np.ndarray, prev: np.ndarray, acc: np.ndarray, counters: np.ndarray,
              x: np.ndarray, p: np.ndarray, dtheta: np.ndarray, dv: np.ndarray, dt: float,
              model: ZuptModel, hist_x: np.ndarray, hist_s: np.ndarray,
              truth: TruthModel) -> int:
    """Process consecutive samples. ``counters[0]``: samples in the current step,
    ``counters[1]``: steps done (the index into ``flags`` and the history rows)."""
    step_n, flags, gm_of, tau_s, q, r_var = model
    observe, c, q_true, tau_true_s, r_true_var = truth
    n = x.shape[0]
    gm_true = np.array([9, 10, 11, 12, 13, 14], dtype=np.int64)
    gm_full = np.full(N_TRUTH, -1, dtype=np.int64)
    for a in range(gm_true.shape[0]):
        gm_full[30 + a] = gm_true[a]
    q_mat = np.diag(q)
    for k in range(dtheta.shape[0]):
        gx, gy, gz = dtheta[k, 0], dtheta[k, 1], dtheta[k, 2]
        ax, ay, az = dv[k, 0], dv[k, 1], dv[k, 2]
        c0 = dcm_rows(s)
        v0, v1, v2 = s[4], s[5], s[6]
        nav_step(s, gx, gy, gz, ax, ay, az, prev[0], prev[1], prev[2], prev[3], prev[4],
                 prev[5], dt, 1.0, False, True, True)
        prev[0], prev[1], prev[2] = gx, gy, gz
        prev[3], prev[4], prev[5] = ax, ay, az
        accumulate_mean(acc, c0, dcm_rows(s), gx, gy, gz, ax, ay, az, dt)
        # specific-force increment in n: the velocity increment without gravity
        acc[0, 18] += s[4] - v0
        acc[1, 18] += s[5] - v1 + gravity_nb(s[7], s[9]) * dt
        acc[2, 18] += s[6] - v2
        counters[0] += 1
        if counters[0] < step_n:
            continue
        t_s = counters[0] * dt
        f30 = build_f(s, acc, t_s, 1.0)
        ft = _extend(f30, n, gm_of, tau_s) * t_s
        phi = _transition(ft)
        xn = phi @ x
        for a in range(n):
            x[a] = xn[a]
        propagate_covariance(p, ft, q_mat, t_s)
        if observe:
            _observe_step(c, _transition(_extend(f30, N_TRUTH, gm_full, tau_true_s) * t_s),
                          phi, q_true, t_s)
        acc[:, :] = 0.0
        counters[0] = 0
        step = counters[1]
        counters[1] += 1
        if step < flags.shape[0] and flags[step]:
            sv = p[3:6, 3:6].copy()
            for j in range(3):
                sv[j, j] += r_var
            ph = p[:, 3:6].copy()
            gain = _gain(sv, ph)
            z = s[4:7] - x[3:6]
            x += gain @ z
            ikh = np.eye(n)
            _add_scaled(ikh, 0, 3, -1.0, gain)
            pn = ikh @ p @ ikh.T + r_var * (gain @ gain.T)
            _symmetric_into(p, pn)
            for a in range(n):
                if not (p[a, a] > 0.0) or not math.isfinite(p[a, a]):
                    return NOT_POSITIVE
            _feedback(s, x)
            if observe:
                _observe_update(c, gain, r_true_var)
        if step < hist_x.shape[0]:
            for i in range(21):
                hist_x[step, i] = x[9 + i]
                hist_s[step, i] = math.sqrt(p[9 + i, 9 + i])
    return OK

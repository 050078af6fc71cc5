"""Covariance-only run of the alignment chain's filter over an ideal rotation path.

The chain's Kalman covariance does not depend on the measurements, only on the motion
(through F) and the noise model. So a path's predicted 1-sigma can be had without
data: feed the chain's own compiled propagation and zero-velocity update
(``bench.nav._chain_loop._accumulate`` and ``end_of_step``) with the ideal
increments of the path. The navigation state is held at rest at the site with zero
velocity, so every innovation is zero and the estimate stays zero; the covariance is
what the chain computes on real data (up to the tiny difference between the true and
the estimated attitude in F).

``kinematics`` gives, per sample, C_r^n at the sample's middle and the ideal gyro and
accelerometer increments in r (static base, Earth rate plus gimbal rates, specific
force opposite to gravity): the same inputs the chain's loop accumulates.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from bench.nav._chain_f import _accumulate
from bench.nav._chain_loop import N_EXT, OK, FilterModel, end_of_step, gravity_nb
from bench.nav.attitude import DEG, dcm_from_euler
from bench.nav.earth import earth_rate_n, gravity

__all__ = ["FilterModel", "covariance_loop", "kinematics"]


def kinematics(inner_deg: np.ndarray, outer_deg: np.ndarray, inner_rate_deg_s: np.ndarray,
               outer_rate_deg_s: np.ndarray, rate_hz: float, lat_rad: float,
               height_m: float, base_attitude_deg: tuple[float, float, float]
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(C_r^n (n,3,3), dtheta_r (n,3) rad, dv_r (n,3) m/s) from the gimbal angles and
    rates at the sample midpoints; C_r^b = R_x(outer) R_y(inner) (conventions.md)."""
    a, b = np.radians(inner_deg), np.radians(outer_deg)
    ca, sa, cb, sb = np.cos(a), np.sin(a), np.cos(b), np.sin(b)
    n = a.size
    c_rb = np.zeros((n, 3, 3))
    # R_x(b) @ R_y(a)
    c_rb[:, 0, 0], c_rb[:, 0, 2] = ca, sa
    c_rb[:, 1, 0], c_rb[:, 1, 1], c_rb[:, 1, 2] = sb * sa, cb, -sb * ca
    c_rb[:, 2, 0], c_rb[:, 2, 1], c_rb[:, 2, 2] = -cb * sa, sb, cb * ca
    c_bn = dcm_from_euler(*(x * DEG for x in base_attitude_deg))
    c_rn = np.matmul(c_bn, c_rb)
    w_ie = earth_rate_n(lat_rad)
    f_n = np.array([0.0, gravity(lat_rad, height_m), 0.0])
    w_br = np.stack([ca * np.radians(outer_rate_deg_s), np.radians(inner_rate_deg_s),
                     sa * np.radians(outer_rate_deg_s)], axis=1)
    dt = 1.0 / rate_hz
    dtheta = (np.matmul(w_ie, c_rn) + w_br) * dt      # C_n^r w_ie^n + w_br^r
    dv = np.matmul(f_n, c_rn) * dt
    return np.ascontiguousarray(c_rn), np.ascontiguousarray(dtheta), np.ascontiguousarray(dv)


@njit(cache=True, nogil=True)
def covariance_loop(p: np.ndarray, s: np.ndarray, acc: np.ndarray, counters: np.ndarray,
                    c_rn: np.ndarray, dtheta: np.ndarray, dv: np.ndarray, dt: float,
                    reverse: bool, model: FilterModel) -> int:
    """The chain loop's covariance part over samples in the given order (reversed by the
    caller for the reverse pass) with the chain's filter ``model`` (its gate is never
    reached: every innovation is zero). Returns the status of the last update (0 = OK)."""
    sign = -1.0 if reverse else 1.0
    est = np.zeros(N_EXT)
    comp = np.zeros(18)
    innov = np.zeros(3)
    g = gravity_nb(s[7], s[9])
    step_n = model.step_n
    for k in range(dtheta.shape[0]):
        _accumulate(acc, c_rn[k], sign * dtheta[k, 0], sign * dtheta[k, 1],
                    sign * dtheta[k, 2], dv[k, 0], dv[k, 1], dv[k, 2], dt)
        acc[1, 18] += g * dt
        counters[0] += 1
        if counters[0] >= step_n:
            status = end_of_step(p, s, est, comp, acc, counters, dt, sign, model, innov)
            if status != OK:
                return status
    return OK

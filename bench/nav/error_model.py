"""Linear strapdown error model (paper eq. 2) as a continuous-time system matrix.

The error state is a superset the filters pick from with ``np.ix_(idx, idx)``:

====  =========================================================  ==========
index state                                                      unit
====  =========================================================  ==========
0-2   phi: platform error (n, u, e); C_est = (I - [phi x]) C_true  rad
3-5   dV: velocity error (n, u, e), estimate minus truth           m/s
6-8   position error (dLat, dh, dLon)                              rad, m, rad
9-11  accelerometer bias grad (x, y, z in r)                       m/s^2
12-14 gyro drift eps (x, y, z in r)                                rad/s
15-17 gyro scale factor dKg (x, y, z)                              1 (not ppm)
18-23 gyro misalignment dG (xy, xz, yx, yz, zx, zy)                rad
24-26 accel scale factor dKa (x, y, z)                             1
27-29 accel misalignment dA (yx, zx, zy)                           rad
====  =========================================================  ==========

Sensor errors follow conventions.md (``w_meas = (I + dK_G + dG) w + eps``, element
(i, j) of dG couples true axis j into measured axis i) and are random constants.
Equations (C = C_r^n, w_in = w_ie + w_en, all errors estimate minus truth):

    dphi/dt = phi x w_in + dw_in - C (dK_G + dG) w_ir^r - C eps
    ddV/dt  = f^n x phi + C (dK_A + dA) f^r + C grad + dV x (2 w_ie + w_en)
              + V x (2 dw_ie + dw_en) + dg
    dLat/dt = dVn/(RM+h) + ...,  dh/dt = dVu,  dLon/dt = dVe/((RN+h) cos L) + ...

including the radius, latitude and height derivatives. The signs are checked against
the strapdown of ``bench/nav/strapdown.py`` by perturbing each state
(tests/test_error_model.py).

API (stable): ``system_matrix(c_rn, w_ir_r, f_r, vel_n, lat_rad, height_m) -> (30, 30)``,
``sensor_coupling(c_rn, w_ir_r, f_r) -> (3, 21), (3, 21)`` (rows phi and dV, columns
9-29), ``discrete_transition(F, dt_s, order=0)``, ``nav_error(est, ref) -> (9,)``,
``errors_to_state(ImuErrors) -> (21,)`` and ``state_to_errors``.
"""

from __future__ import annotations

import math

import numpy as np

from bench.nav import earth
from bench.nav.attitude import ARCSEC, attitude_error, skew
from bench.nav.imu_errors import DEG_H, PPM, ImuErrors

N_STATES = 30
PHI = np.arange(0, 3)
DV = np.arange(3, 6)
POS = np.arange(6, 9)
ACC_BIAS = np.arange(9, 12)
GYRO_DRIFT = np.arange(12, 15)
GYRO_SF = np.arange(15, 18)
GYRO_MIS = np.arange(18, 24)
ACC_SF = np.arange(24, 27)
ACC_MIS = np.arange(27, 30)
SENSOR = np.arange(9, 30)
NAMES = ("phi_n", "phi_u", "phi_e", "dVn", "dVu", "dVe", "dLat", "dh", "dLon",
         "Vx", "Vy", "Vz", "eps_x", "eps_y", "eps_z", "dKgx", "dKgy", "dKgz",
         "dKgxy", "dKgxz", "dKgyx", "dKgyz", "dKgzx", "dKgzy", "dKax", "dKay", "dKaz",
         "dKayx", "dKazx", "dKazy")

_GYRO_MIS_IJ = ((0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1))
_ACC_MIS_IJ = ((1, 0), (2, 0), (2, 1))


def sensor_coupling(c_rn: np.ndarray, w_ir_r: np.ndarray,
                    f_r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Blocks F[0:3, 9:30] (attitude rows) and F[3:6, 9:30] (velocity rows)."""
    c = np.asarray(c_rn, dtype=float)
    w = np.asarray(w_ir_r, dtype=float)
    f = np.asarray(f_r, dtype=float)
    g_phi = np.zeros((3, 21))
    g_dv = np.zeros((3, 21))
    g_dv[:, 0:3] = c                          # accel bias
    g_phi[:, 3:6] = -c                        # gyro drift
    for i in range(3):
        g_phi[:, 6 + i] = -c[:, i] * w[i]     # gyro scale factor
        g_dv[:, 15 + i] = c[:, i] * f[i]      # accel scale factor
    for k, (i, j) in enumerate(_GYRO_MIS_IJ):
        g_phi[:, 9 + k] = -c[:, i] * w[j]
    for k, (i, j) in enumerate(_ACC_MIS_IJ):
        g_dv[:, 18 + k] = c[:, i] * f[j]
    return g_phi, g_dv


def _radii_and_slopes(lat_rad: float) -> tuple[float, float, float, float]:
    """RM, RN and their latitude derivatives dRM/dL, dRN/dL."""
    sl, cl = math.sin(lat_rad), math.cos(lat_rad)
    w2 = 1.0 - earth.ECC2 * sl * sl
    rm, rn = earth.radii(lat_rad)
    drn = earth.SEMI_MAJOR_M * earth.ECC2 * sl * cl / w2 ** 1.5
    drm = 3.0 * earth.SEMI_MAJOR_M * (1.0 - earth.ECC2) * earth.ECC2 * sl * cl / w2 ** 2.5
    return rm, rn, drm, drn


def _gravity_slopes(lat_rad: float, height_m: float) -> tuple[float, float]:
    """d g / d lat (per rad) and d g / d h (per m) of the normal gravity magnitude."""
    dl = 1e-6
    g_lat = (earth.gravity(lat_rad + dl, height_m) - earth.gravity(lat_rad - dl, height_m))
    dh = 1.0
    g_h = (earth.gravity(lat_rad, height_m + dh) - earth.gravity(lat_rad, height_m - dh))
    return g_lat / (2 * dl), g_h / (2 * dh)


def system_matrix(c_rn: np.ndarray, w_ir_r: np.ndarray, f_r: np.ndarray,
                  vel_n: np.ndarray, lat_rad: float, height_m: float) -> np.ndarray:
    """Continuous-time F (30, 30) at one instant: d(dx)/dt = F dx.

    ``w_ir_r`` and ``f_r`` are the IMU's angular rate (rad/s) and specific force (m/s^2)
    in r, ``vel_n`` the velocity N-U-E; errors are estimate minus truth.
    """
    c = np.asarray(c_rn, dtype=float)
    v = np.asarray(vel_n, dtype=float)
    vn, _, ve = v
    lat, h = float(lat_rad), float(height_m)
    sl, cl, tl = math.sin(lat), math.cos(lat), math.tan(lat)
    rm0, rn0, drm, drn = _radii_and_slopes(lat)
    rm, rn = rm0 + h, rn0 + h
    om = earth.EARTH_RATE_RAD_S
    w_ie = om * np.array([cl, sl, 0.0])
    w_en = np.array([ve / rn, ve * tl / rn, -vn / rm])
    f_n = c @ np.asarray(f_r, dtype=float)

    # partial derivatives of w_ie and w_en: columns dV (n, u, e) and pos (dLat, dh, dLon)
    j_ie_pos = np.zeros((3, 3))
    j_ie_pos[:, 0] = om * np.array([-sl, cl, 0.0])
    j_en_dv = np.array([[0.0, 0.0, 1.0 / rn], [0.0, 0.0, tl / rn], [-1.0 / rm, 0.0, 0.0]])
    j_en_pos = np.zeros((3, 3))
    j_en_pos[:, 0] = [-ve * drn / rn**2, ve * (1.0 / (cl * cl * rn) - tl * drn / rn**2),
                      vn * drm / rm**2]
    j_en_pos[:, 1] = [-ve / rn**2, -ve * tl / rn**2, vn / rm**2]

    F = np.zeros((N_STATES, N_STATES))
    # attitude
    F[0:3, 0:3] = -skew(w_ie + w_en)
    F[0:3, 3:6] = j_en_dv
    F[0:3, 6:9] = j_ie_pos + j_en_pos
    # velocity
    F[3:6, 0:3] = skew(f_n)
    F[3:6, 3:6] = -skew(2.0 * w_ie + w_en) + skew(v) @ j_en_dv
    F[3:6, 6:9] = skew(v) @ (2.0 * j_ie_pos + j_en_pos)
    g_lat, g_h = _gravity_slopes(lat, h)
    F[4, 6] += -g_lat   # g^n = (0, -g, 0)
    F[4, 7] += -g_h
    # position
    F[6, 3] = 1.0 / rm
    F[6, 6] = -vn * drm / rm**2
    F[6, 7] = -vn / rm**2
    F[7, 4] = 1.0
    F[8, 5] = 1.0 / (rn * cl)
    F[8, 6] = ve * (sl / (rn * cl * cl) - drn / (rn * rn * cl))
    F[8, 7] = -ve / (rn * rn * cl)
    # sensors
    g_phi, g_dv = sensor_coupling(c, w_ir_r, f_r)
    F[0:3, 9:30] = g_phi
    F[3:6, 9:30] = g_dv
    return F


def discrete_transition(F: np.ndarray, dt_s: float, order: int = 0) -> np.ndarray:
    """Phi = exp(F dt): exact (``order=0``, scipy expm) or Taylor series of ``order`` terms."""
    if dt_s < 0 or not math.isfinite(dt_s):
        raise ValueError(f"dt_s={dt_s!r} must be finite and >= 0 s")
    a = np.asarray(F, dtype=float) * dt_s
    if order == 0:
        import scipy.linalg  # loaded when first needed, not on import

        return scipy.linalg.expm(a)
    out = np.eye(a.shape[0])
    term = np.eye(a.shape[0])
    for k in range(1, order + 1):
        term = term @ a / k
        out = out + term
    return out


def nav_error(est, ref) -> np.ndarray:
    """(phi, dV, dLat, dh, dLon) of NavState ``est`` relative to ``ref`` (estimate - truth)."""
    out = np.empty(9)
    out[0:3] = attitude_error(est.c_rn, ref.c_rn)
    out[3:6] = est.vel_n - ref.vel_n
    out[6] = est.lat_rad - ref.lat_rad
    out[7] = est.height_m - ref.height_m
    out[8] = est.lon_rad - ref.lon_rad
    return out


def errors_to_state(errors: ImuErrors) -> np.ndarray:
    """ImuErrors (report units) -> states 9-29 in SI (m/s^2, rad/s, 1, rad)."""
    return np.concatenate([errors.accel_bias_mps2(), errors.gyro_drift_rad_s(),
                           errors.gyro_scale_factor_ppm * PPM,
                           errors.gyro_misalignment_arcsec * ARCSEC,
                           errors.accel_scale_factor_ppm * PPM,
                           errors.accel_misalignment_arcsec * ARCSEC])


def state_to_errors(x: np.ndarray) -> ImuErrors:
    """States 9-29 (or a full 30-vector) in SI -> ImuErrors in report units."""
    x = np.asarray(x, dtype=float)
    s = x[9:30] if x.shape[0] == N_STATES else x
    if s.shape != (21,):
        raise ValueError(f"need 21 sensor states or a 30-state vector, got shape {x.shape}")
    return ImuErrors(gyro_scale_factor_ppm=s[6:9] / PPM,
                     gyro_misalignment_arcsec=s[9:15] / ARCSEC,
                     gyro_drift_deg_h=s[3:6] / DEG_H,
                     accel_bias_ug=s[0:3] / earth.UG_MPS2,
                     accel_scale_factor_ppm=s[15:18] / PPM,
                     accel_misalignment_arcsec=s[18:21] / ARCSEC)

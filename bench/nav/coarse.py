"""Anti-disturbance coarse alignment in the inertial frame i0 (method.md, flow step 1).

    C_r^n(t) = C_i0^n(t) C_r0^i0 C_r^r0(t)

- ``C_r^r0(t)``: the gyros alone (rotation of the IMU against inertial space since t=0),
  so it works while the IMU turns;
- ``C_i0^n(t)``: Earth's rotation, known: the n frame turns against i0 about the Earth
  axis at w_ie;
- ``C_r0^i0``: constant, solved from integrated specific force. In r0 the gyros and
  accelerometers give u_r0(t) = int C_r^r0 f^r dt; in i0 the same vector is
  u_i0(t) = int C_n^i0 g_up dt (the specific force of a base at rest is g up). Base sway
  and vibration only add a bounded velocity to u, which the integral averages out. The
  vectors at several times are matched by the SVD solution of Wahba's problem.

Accuracy on a turning IMU. The heading comes from how far Earth's rotation carries the
gravity vector through i0 during the window: w_ie cos(lat) t_s, about 1 deg (3500") at
t_s = 305 s. The gyro scale-factor and misalignment errors, not yet calibrated, act on
every turn of the path and leave C_r^r0 off by up to 120" (paper errors, self-calibration
path), piecewise constant between turns. The method reads that as Earth rate: about
1 % of the swing, tenths of a degree of heading. Paper scenario at heading 1 deg:
-0.43 deg, of which -0.34 deg is the gyro errors on the turns and -0.10 deg the
accelerometer bias; over the heading h it goes as A cos h + B sin h (a body-fixed
equivalent drift), amplitude 0.70 deg, and 1.15 deg with gyro errors at method.md's
long-storage sizes (300 ppm, 60"). The alignment is exact on error-free data; the
calibration filter that follows estimates these errors and removes the heading error.
tests/test_coarse.py predicts the gyro part to first order from the attitude error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bench.nav.attitude import quat_to_dcm, skew
from bench.nav.earth import EARTH_RATE_RAD_S, earth_rate_n, gravity


@dataclass
class CoarseResult:
    """C_r^n at the end of the data and the pieces it came from."""

    c_rn: np.ndarray       # C_r^n at t_s
    c_r0_i0: np.ndarray    # the constant solved from the specific-force vectors
    t_s: float
    residual_rad: float    # rms angle between matched vectors (quality indicator)


def earth_rotation_i0_n(t_s: float, lat_rad: float) -> np.ndarray:
    """C_n^i0(t): the n frame at time t seen from the inertial frame i0 (n at t=0)."""
    w = earth_rate_n(lat_rad) / EARTH_RATE_RAD_S
    a = EARTH_RATE_RAD_S * t_s
    k = skew(w)
    return np.eye(3) + np.sin(a) * k + (1.0 - np.cos(a)) * (k @ k)


def gravity_integral_i0(t_s: float, lat_rad: float, height_m: float) -> np.ndarray:
    """u_i0(t) = int_0^t C_n^i0(tau) (0, g, 0) dtau, in closed form."""
    w = earth_rate_n(lat_rad) / EARTH_RATE_RAD_S
    k = skew(w)
    om = EARTH_RATE_RAD_S
    a = om * t_s
    integral = t_s * np.eye(3) + (1.0 - np.cos(a)) / om * k + (t_s - np.sin(a) / om) * (k @ k)
    return integral @ np.array([0.0, gravity(lat_rad, height_m), 0.0])


def wahba(ref: np.ndarray, obs: np.ndarray) -> np.ndarray:
    """Rotation C minimising sum |ref_j - C obs_j|^2 (SVD solution)."""
    b = ref.T @ obs
    u, _, vt = np.linalg.svd(b)
    d = np.sign(np.linalg.det(u @ vt))
    return u @ np.diag([1.0, 1.0, d]) @ vt


def vector_marks(n_samples: int, n_vectors: int = 20) -> np.ndarray:
    """Sample counts at which the vectors are taken: n_vectors from a quarter of the
    window to its end (integrals that long average the sway)."""
    return np.unique(np.linspace(n_samples // 4, n_samples, n_vectors).astype(np.int64))


def coarse_align(dtheta_rad: np.ndarray, dv_mps: np.ndarray, rate_hz: float,
                 lat_rad: float, height_m: float, n_vectors: int = 20) -> CoarseResult:
    """i0 coarse alignment over all given samples (starting at t=0); C_r^n at their end."""
    dtheta = np.ascontiguousarray(dtheta_rad, dtype=float)
    dv = np.ascontiguousarray(dv_mps, dtype=float)
    n = dtheta.shape[0]
    if n < 2 * n_vectors:
        raise ValueError(f"coarse alignment needs at least {2 * n_vectors} samples, got {n}")
    marks = vector_marks(n, n_vectors)
    q_out = np.zeros((marks.size, 4))
    u_out = np.zeros((marks.size, 3))
    from bench.nav import _coarse_loop  # compiled: numba loads on first use, not on import

    _coarse_loop.coarse_loop(dtheta, dv, marks, q_out, u_out)
    times = marks / rate_hz
    ref = np.array([gravity_integral_i0(t, lat_rad, height_m) for t in times])
    c_r0_i0 = wahba(ref, u_out)
    t_end = n / rate_hz
    c_rn = earth_rotation_i0_n(t_end, lat_rad).T @ c_r0_i0 @ quat_to_dcm(q_out[-1])
    fit = ref - u_out @ c_r0_i0.T
    residual = float(np.sqrt(np.mean(np.sum(fit**2, axis=1)
                                      / np.maximum(np.sum(ref**2, axis=1), 1e-30))))
    return CoarseResult(c_rn, c_r0_i0, t_end, residual)

"""PWCS SVD observability of a rotation path (method.md "Observability", paper Table 1).

The method (Goshen-Meskin & Bar-Itzhack 1992, piece-wise constant system):

1. Split the path (or one of its phases) into segments of ``segment_s`` (longer on a
   span of more than ``MAX_SEGMENTS`` of them, so the cost is bounded). In segment j
   the system matrix F_j is taken constant, evaluated at the segment's midpoint: static
   base at the site latitude and the given base attitude, ``C_r^n = C_b^n C_r^b`` from
   the path's ideal gimbal angles, ``w_ir^r`` = Earth rate seen in r plus the gimbal
   rates, ``f^r = C_n^r (-g^n)``. F_j is the error model of method.md restricted to the
   analysed states (the other states are taken as zero / known).
2. Measurement: zero velocity, ``H = [0 I 0]`` on dV (n, u, e).
3. Segment SOM ``Q_j = [H; H F_j; ...; H F_j^(n-1)]`` (time-scaled, below); the
   stripped observability matrix is the stack of the Q_j (transitions stripped).
4. SVD of the stack, after scaling the states (below): ``Q_s D = U S V^T``.

Choices (the paper does not state them):

- **Scaling.** Column k of Q_s is multiplied by the a-priori magnitude of state k
  (``A_PRIORI``: the paper's truth-error sizes: 100 ug, 100 ppm, 30", 1' of attitude,
  0.01 m/s of velocity...). Each scaled state is then "one typical error", so the units
  (rad vs ppm) do not decide the answer. The stack is also divided by sqrt(segments),
  which changes no degree.
- **Dominant singular value.** State k's dominant singular value is sigma_i of the right
  singular vector v_i with the largest |component| on state k, ``i = argmax_i |V[k, i]|``;
  its degree is ``sigma_i / sigma_max``. (That is the singular direction along which
  the state is mostly estimated; a state that is estimable only mixed with others
  inherits the weak direction it dominates.)
- **Powers and time scale.** Q_j's rows are ``H (tau F_j)^k / k!`` for k < n (n = the
  number of analysed states): the Taylor coefficients of the velocity response over a
  time scale tau, so that rows of different derivative order (1/s^k) are commensurate.
  tau = ``TIME_SCALE_S`` = 10 s, about one turn plus its dwell on our path. The degrees
  of the states seen through higher derivatives (scale factors, misalignments) grow
  with tau; which states are observable at all (degree ~0 or not) does not.
- **Cross-check.** ``covariance_reduction`` runs a zero-velocity Kalman covariance over
  the same span with real transitions; sigma_end / sigma_0 is free of the choices above.

F is ``bench.nav.error_model.system_matrix`` (the filters' own F) at V = 0, in its
30-state layout (``STATE_NAMES``): phi 0-2, dV 3-5, position 6-8, accel bias 9-11, gyro
drift 12-14, gyro SF 15-17, gyro misalignment 18-23 (xy, xz, yx, yz, zx, zy), accel SF
24-26, accel misalignment 27-29 (yx, zx, zy).
"""

from __future__ import annotations

import math

import numpy as np

from bench.nav import error_model
from bench.nav.attitude import ARCSEC, DEG, dcm_from_euler, gimbal_dcm
from bench.nav.earth import UG_MPS2, check_latitude, earth_rate_n, gravity

STATE_NAMES: tuple[str, ...] = tuple(error_model.NAMES)
INDEX = {name: k for k, name in enumerate(STATE_NAMES)}

# The calibration filter's 18 states (method.md) and what the report calls calibrated.
CALIBRATION_STATES: tuple[str, ...] = STATE_NAMES[0:6] + STATE_NAMES[9:12] + STATE_NAMES[15:24]
CALIBRATED_PARAMETERS: tuple[str, ...] = STATE_NAMES[9:12] + STATE_NAMES[15:24]

# Paper Table 1 (method.md): degrees of its own path.
PAPER_TABLE1: dict[str, float] = {
    "dVn": 1.0, "dVu": 1.0, "dVe": 1.0, "Vx": 0.902, "Vy": 0.848, "Vz": 0.650,
    "dKgx": 0.516, "dKgy": 0.660, "dKgz": 0.729, "dKgxy": 0.516, "dKgxz": 0.490,
    "dKgyx": 0.402, "dKgyz": 0.516, "dKgzx": 0.029, "dKgzy": 0.477,
}

_PPM = 1e-6
_DEG_H = DEG / 3600.0
# A-priori magnitudes in the states' SI units (rad, m/s, rad/m/rad, m/s^2, rad/s, -, rad).
A_PRIORI = np.array(
    [60 * ARCSEC] * 3 + [0.01] * 3 + [1.0 / 6.4e6, 1.0, 1.0 / 6.4e6]
    + [100 * UG_MPS2] * 3 + [0.01 * _DEG_H] * 3 + [100 * _PPM] * 3 + [30 * ARCSEC] * 6
    + [100 * _PPM] * 3 + [30 * ARCSEC] * 3)

TIME_SCALE_S = 10.0
# At most this many segments, so the analysis costs bounded memory and time (each
# segment's SOM block is 3n x n floats) whatever the span: a longer span gets longer
# segments. Every built-in path (at most 1440 s) keeps its 1 s segments.
MAX_SEGMENTS = 4096


def segment_count(span_s: float, segment_s: float) -> int:
    """Segments of about ``segment_s`` over ``span_s``, at most MAX_SEGMENTS."""
    if not (math.isfinite(span_s) and span_s > 0 and segment_s > 0):
        raise ValueError(f"span {span_s:g} s and segment {segment_s:g} s: expected "
                         "finite positive durations")
    return max(1, min(MAX_SEGMENTS, round(span_s / segment_s)))


def segment_kinematics(path, segment_s: float, latitude_deg: float,
                       base_attitude_deg: tuple[float, float, float],
                       window_s: tuple[float, float] | None = None):
    """Per segment midpoint: C_r^n (m,3,3), w_ir^r (m,3) rad/s, f^r (m,3) m/s^2; m from
    ``segment_count``."""
    t0, t1 = window_s if window_s is not None else (0.0, path.duration_s)
    m = segment_count(t1 - t0, segment_s)
    t = t0 + (np.arange(m) + 0.5) * (t1 - t0) / m
    inner, outer = path.angles_deg(t)
    w_in, w_out = path.rates_deg_s(t)
    lat = latitude_deg * DEG
    c_bn = dcm_from_euler(*(a * DEG for a in base_attitude_deg))
    w_ie_n = earth_rate_n(lat)
    up_force_n = np.array([0.0, gravity(lat, 0.0), 0.0])
    c_rn = np.empty((m, 3, 3))
    w_ir = np.empty((m, 3))
    f_r = np.empty((m, 3))
    for k in range(m):
        a_in, a_out = inner[k] * DEG, outer[k] * DEG
        c_rb = gimbal_dcm(a_in, a_out)
        c_rn[k] = c_bn @ c_rb
        # gimbal rate of r relative to b, in r: inner about r's y, outer about b's x
        c_in = math.cos(a_in)
        s_in = math.sin(a_in)
        w_br_r = np.array([c_in * w_out[k] * DEG, w_in[k] * DEG, s_in * w_out[k] * DEG])
        w_ir[k] = c_rn[k].T @ w_ie_n + w_br_r
        f_r[k] = c_rn[k].T @ up_force_n
    return c_rn, w_ir, f_r


def stripped_observability_matrix(path, state_names: tuple[str, ...] = CALIBRATION_STATES,
                                  latitude_deg: float = 39.9, segment_s: float = 1.0,
                                  base_attitude_deg: tuple[float, float, float] = (1.0, 0.5, 0.2),
                                  window_s: tuple[float, float] | None = None,
                                  time_scale_s: float = TIME_SCALE_S) -> np.ndarray:
    """The scaled SOM stack (rows: segments x powers x 3 velocity outputs)."""
    check_latitude(latitude_deg)
    unknown = [s for s in state_names if s not in INDEX]
    if unknown:
        raise ValueError(f"unknown state(s) {unknown}, expected names from {STATE_NAMES}")
    idx = np.array([INDEX[s] for s in state_names])
    vel = [list(state_names).index(s) for s in ("dVn", "dVu", "dVe") if s in state_names]
    if len(vel) != 3:
        raise ValueError("the analysed states must include dVn, dVu, dVe (the measurement)")
    n = len(idx)
    H = np.zeros((3, n))
    H[[0, 1, 2], vel] = 1.0
    scale = A_PRIORI[idx]
    c_rn, w_ir, f_r = segment_kinematics(path, segment_s, latitude_deg, base_attitude_deg,
                                         window_s)
    lat = latitude_deg * DEG
    m = len(c_rn)
    zero_v = np.zeros(3)
    blocks = np.empty((m, 3 * n, n))
    for j in range(m):
        F = error_model.system_matrix(c_rn[j], w_ir[j], f_r[j], zero_v, lat,
                                      0.0)[np.ix_(idx, idx)]
        F = F * scale[None, :] / scale[:, None]   # in scaled states x = D z
        row = H * scale[None, :]
        for p in range(n):
            blocks[j, 3 * p:3 * p + 3] = row
            row = row @ F * (time_scale_s / (p + 1))   # H (tau F)^k / k!
    return blocks.reshape(m * 3 * n, n) / math.sqrt(m)


def observability(path, state_names: tuple[str, ...] = CALIBRATION_STATES,
                  latitude_deg: float = 39.9, segment_s: float = 1.0,
                  base_attitude_deg: tuple[float, float, float] = (1.0, 0.5, 0.2),
                  phase: str | None = None,
                  time_scale_s: float = TIME_SCALE_S) -> dict[str, float]:
    """Degree of observability of each state, in [0, 1] (see the module docstring).

    ``phase`` restricts the analysis to one of the path's named phases (the calibration
    filter runs during "calibration"); None analyses the whole path.
    """
    window = _phase_window(path, phase)
    q = stripped_observability_matrix(path, state_names, latitude_deg, segment_s,
                                      base_attitude_deg, window, time_scale_s)
    # the tall stack's singular values and right vectors are those of its QR factor R
    _, sigma, vt = np.linalg.svd(np.linalg.qr(q, mode="r"))
    dominant = np.argmax(np.abs(vt), axis=0)   # for each state, its singular direction
    return {name: float(sigma[dominant[k]] / sigma[0]) for k, name in enumerate(state_names)}


def covariance_reduction(path, state_names: tuple[str, ...] = CALIBRATION_STATES,
                         latitude_deg: float = 39.9, segment_s: float = 1.0,
                         base_attitude_deg: tuple[float, float, float] = (1.0, 0.5, 0.2),
                         phase: str | None = None, velocity_sigma_mps: float = 1e-3
                         ) -> dict[str, float]:
    """Cross-check of the SVD degrees with real transitions: a Kalman covariance run.

    P0 = diag(A_PRIORI^2), transitions exp(F_j dt) (10-term series) between segments, one zero-
    velocity update of ``velocity_sigma_mps`` per segment, no process noise. Returns
    sigma_end / sigma_0 per state: near 0 = well estimated by the path, 1 = not at all.
    """
    check_latitude(latitude_deg)
    idx = np.array([INDEX[s] for s in state_names])
    window = _phase_window(path, phase)
    c_rn, w_ir, f_r = segment_kinematics(path, segment_s, latitude_deg, base_attitude_deg,
                                         window)
    t0, t1 = window if window is not None else (0.0, path.duration_s)
    dt = (t1 - t0) / len(c_rn)
    n = len(idx)
    scale = A_PRIORI[idx]
    p = np.eye(n)                                   # in scaled states
    h = np.zeros((3, n))
    for r, name in enumerate(("dVn", "dVu", "dVe")):
        h[r, list(state_names).index(name)] = 1.0 * scale[list(state_names).index(name)]
    r_meas = np.eye(3) * velocity_sigma_mps**2
    lat = latitude_deg * DEG
    for j in range(len(c_rn)):
        F = error_model.system_matrix(c_rn[j], w_ir[j], f_r[j], np.zeros(3), lat,
                                      0.0)[np.ix_(idx, idx)]
        phi = error_model.discrete_transition(F * scale[None, :] / scale[:, None], dt,
                                              order=10)
        p = phi @ p @ phi.T
        s = h @ p @ h.T + r_meas
        k = np.linalg.solve(s, h @ p).T
        a = np.eye(n) - k @ h
        p = a @ p @ a.T + k @ r_meas @ k.T          # Joseph form
    return {name: float(math.sqrt(max(p[k, k], 0.0))) for k, name in enumerate(state_names)}


def _phase_window(path, phase: str | None) -> tuple[float, float] | None:
    """(start, end) of the named phase, None for the whole path."""
    if phase is None:
        return None
    spans = [(a, b) for a, b, name in path.phases if name == phase]
    if not spans:
        raise ValueError(f"path {path.name!r} has no phase {phase!r}, expected one of "
                         f"{[p[2] for p in path.phases]}")
    return spans[0]

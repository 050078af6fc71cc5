"""Attitude math in the project's frames: DCM, quaternion, rotation vector, Euler angles.

Frames (``shared/spec/conventions.md``): n = North-Up-East; b and r have x forward,
y up, z right. ``C_b^n`` maps body vectors into n. Heading is clockwise from north
about up, pitch is nose up, roll is right wing down, so

    C_b^n = R_y(-heading) @ R_z(pitch) @ R_x(roll)

where ``R_a(angle)`` is the right-handed rotation about axis a. Quaternions are
scalar-first ``[q0, q1, q2, q3]`` and represent the same rotation as the DCM.
"""

from __future__ import annotations

import math

import numpy as np

ARCSEC = math.pi / 180.0 / 3600.0  # rad per arcsec
DEG = math.pi / 180.0


def rot_x(angle_rad: float) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle_rad: float) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle_rad: float) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrix: skew(a) @ b == cross(a, b)."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def dcm_from_euler(heading_rad: float, pitch_rad: float, roll_rad: float) -> np.ndarray:
    """C_b^n from heading, pitch, roll (rad)."""
    return rot_y(-heading_rad) @ rot_z(pitch_rad) @ rot_x(roll_rad)


def heading_rad(c_bn: np.ndarray) -> np.ndarray:
    """Heading (rad, [0, 2 pi)) of C_b^n, or of each of a stack (..., 3, 3)."""
    # body x in n: [cos p cos h, sin p, cos p sin h]
    return np.arctan2(c_bn[..., 2, 0], c_bn[..., 0, 0]) % (2.0 * math.pi)


def euler_from_dcm(c_bn: np.ndarray) -> tuple[float, float, float]:
    """(heading, pitch, roll) in rad from C_b^n; heading in [0, 2 pi)."""
    pitch = math.asin(max(-1.0, min(1.0, c_bn[1, 0])))
    heading = float(heading_rad(c_bn))
    # up row: [sin p, cos p cos r, -cos p sin r]
    roll = math.atan2(-c_bn[1, 2], c_bn[1, 1])
    return heading, pitch, roll


def gimbal_dcm(inner_rad: float | np.ndarray, outer_rad: float | np.ndarray) -> np.ndarray:
    """C_r^b = R_x(outer) @ R_y(inner) for inner (azimuth, about r's y) and outer (about
    b's x) gimbal angles; arrays of angles give a stack (..., 3, 3)."""
    ci: float | np.ndarray
    si: float | np.ndarray
    co: float | np.ndarray
    so: float | np.ndarray
    shape: tuple[int, ...] | None = None
    if np.ndim(inner_rad) == 0 and np.ndim(outer_rad) == 0:
        ci, si = math.cos(inner_rad), math.sin(inner_rad)
        co, so = math.cos(outer_rad), math.sin(outer_rad)
    else:
        ci, si = np.cos(inner_rad), np.sin(inner_rad)
        co, so = np.cos(outer_rad), np.sin(outer_rad)
        shape = np.broadcast_shapes(np.shape(ci), np.shape(co))
    rows = ((ci, 0.0, si), (so * si, co, -so * ci), (-co * si, so, co * ci))
    return _matrix(rows, shape)


def _matrix(rows: tuple, shape: tuple[int, ...] | None) -> np.ndarray:
    """A 3x3 matrix from its rows of scalars (``shape`` None), or a stack (*shape, 3, 3)
    from rows of arrays and constants."""
    if shape is None:
        return np.array(rows, dtype=float)
    return np.stack([np.stack([np.broadcast_to(e, shape) for e in row], -1)
                     for row in rows], -2)


def rotvec_to_dcm(phi: np.ndarray) -> np.ndarray:
    """Rodrigues: DCM of a rotation by |phi| about phi."""
    a = float(np.linalg.norm(phi))
    k = skew(phi)
    if a < 1e-8:
        return np.eye(3) + k * (1.0 - a * a / 6.0) + k @ k * (0.5 - a * a / 24.0)
    return np.eye(3) + k * (math.sin(a) / a) + k @ k * ((1.0 - math.cos(a)) / (a * a))


def dcm_to_rotvec(c: np.ndarray) -> np.ndarray:
    """Rotation vector of a DCM (angle < pi)."""
    q = dcm_to_quat(c)
    return quat_to_rotvec(q)


def rotvec_to_quat(phi: np.ndarray) -> np.ndarray:
    a = float(np.linalg.norm(phi))
    h = 0.5 * a
    if a < 1e-8:
        s = 0.5 - a * a / 48.0
    else:
        s = math.sin(h) / a
    return np.array([math.cos(h), s * phi[0], s * phi[1], s * phi[2]])


def quat_to_rotvec(q: np.ndarray) -> np.ndarray:
    q = q if q[0] >= 0 else -q
    v = q[1:]
    sn = float(np.linalg.norm(v))
    if sn < 1e-12:
        return 2.0 * v / q[0]
    return v * (2.0 * math.atan2(sn, q[0]) / sn)


def quat_multiply(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product p * q (rotation q first, then p, as for DCMs P @ Q)."""
    p0, p1, p2, p3 = p
    q0, q1, q2, q3 = q
    return np.array([
        p0 * q0 - p1 * q1 - p2 * q2 - p3 * q3,
        p0 * q1 + p1 * q0 + p2 * q3 - p3 * q2,
        p0 * q2 - p1 * q3 + p2 * q0 + p3 * q1,
        p0 * q3 + p1 * q2 - p2 * q1 + p3 * q0,
    ])


def quat_to_dcm(q: np.ndarray) -> np.ndarray:
    """The DCM of a quaternion (normalised first), or of each of a stack (..., 4)."""
    q = np.asarray(q, dtype=float)
    shape: tuple[int, ...] | None = None
    if q.ndim == 1:
        q0, q1, q2, q3 = q / np.linalg.norm(q)
    else:
        q0, q1, q2, q3 = np.moveaxis(q / np.linalg.norm(q, axis=-1, keepdims=True), -1, 0)
        shape = q.shape[:-1]
    return _matrix(((q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3, 2 * (q1 * q2 - q0 * q3),
                     2 * (q1 * q3 + q0 * q2)),
                    (2 * (q1 * q2 + q0 * q3), q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3,
                     2 * (q2 * q3 - q0 * q1)),
                    (2 * (q1 * q3 - q0 * q2), 2 * (q2 * q3 + q0 * q1),
                     q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3)), shape)


def dcm_to_quat(c: np.ndarray) -> np.ndarray:
    """Scalar-first unit quaternion of a DCM (Shepperd's method, q0 >= 0)."""
    tr = c[0, 0] + c[1, 1] + c[2, 2]
    cand = np.array([tr, c[0, 0], c[1, 1], c[2, 2]])
    i = int(np.argmax(cand))
    if i == 0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = [0.25 * s, (c[2, 1] - c[1, 2]) / s, (c[0, 2] - c[2, 0]) / s, (c[1, 0] - c[0, 1]) / s]
    elif i == 1:
        s = 2.0 * math.sqrt(1.0 + 2 * c[0, 0] - tr)
        q = [(c[2, 1] - c[1, 2]) / s, 0.25 * s, (c[0, 1] + c[1, 0]) / s, (c[0, 2] + c[2, 0]) / s]
    elif i == 2:
        s = 2.0 * math.sqrt(1.0 + 2 * c[1, 1] - tr)
        q = [(c[0, 2] - c[2, 0]) / s, (c[0, 1] + c[1, 0]) / s, 0.25 * s, (c[1, 2] + c[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + 2 * c[2, 2] - tr)
        q = [(c[1, 0] - c[0, 1]) / s, (c[0, 2] + c[2, 0]) / s, (c[1, 2] + c[2, 1]) / s, 0.25 * s]
    out = np.array(q)
    return out if out[0] >= 0 else -out


def attitude_error(c_est: np.ndarray, c_true: np.ndarray) -> np.ndarray:
    """Small-angle platform error phi in n (rad): C_est = (I - [phi x]) C_true."""
    e = c_true @ c_est.T  # = I + [phi x] to first order
    return np.array([e[2, 1] - e[1, 2], e[0, 2] - e[2, 0], e[1, 0] - e[0, 1]]) * 0.5


def euler_difference_arcsec(c_est: np.ndarray, c_true: np.ndarray) -> np.ndarray:
    """(heading, pitch, roll) of estimate minus truth, arcsec, heading wrapped to +-180 deg."""
    he, pe, re = euler_from_dcm(c_est)
    ht, pt, rt = euler_from_dcm(c_true)
    dh = (he - ht + math.pi) % (2 * math.pi) - math.pi
    dr = (re - rt + math.pi) % (2 * math.pi) - math.pi
    return np.array([dh, pe - pt, dr]) / ARCSEC

"""Independent analytic IMU increments for the navigation tests (no simulator).

A static site on the rotating Earth, a base with fixed attitude C_b^n, and a dual-axis
gimbal whose angles are piecewise linear in time (constant rates, breakpoints on sample
boundaries). The gyro increment is the integral of w_ir^r, the accelerometer increment
the integral of f^r = C_n^r (-g^n), both by 4-point Gauss-Legendre quadrature per slot
(exact to ~1e-16 for these smooth integrands over 5 ms).
"""

from __future__ import annotations

import numpy as np

from bench.nav.attitude import gimbal_dcm
from bench.nav.earth import earth_rate_n, gravity_n

_GL_X, _GL_W = np.polynomial.legendre.leggauss(4)


def static_increments(c_rn: np.ndarray, lat_rad: float, height_m: float, n: int,
                      rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact increments of a motionless IMU: C_n^r w_ie^n dt and C_n^r (-g^n) dt."""
    dt = 1.0 / rate_hz
    c_nr = c_rn.T
    w = c_nr @ earth_rate_n(lat_rad) * dt
    f = c_nr @ (-gravity_n(lat_rad, height_m)) * dt
    return np.tile(w, (n, 1)), np.tile(f, (n, 1))


class GimbalMotion:
    """Gimbal angles piecewise linear in time: segments of (duration_s, inner, outer rates)."""

    def __init__(self, segments: list[tuple[float, float, float]], inner0_rad: float = 0.0,
                 outer0_rad: float = 0.0) -> None:
        self.t0 = np.concatenate([[0.0], np.cumsum([s[0] for s in segments])])
        self.rates = np.array([[s[1], s[2]] for s in segments] + [[0.0, 0.0]])
        ang = [np.array([inner0_rad, outer0_rad])]
        for (dur, w1, w2) in segments:
            ang.append(ang[-1] + dur * np.array([w1, w2]))
        self.a0 = np.array(ang)

    def angles(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(inner, outer, inner rate, outer rate) at times t."""
        t = np.asarray(t, dtype=float)
        seg = np.clip(np.searchsorted(self.t0, t, side="right") - 1, 0, len(self.t0) - 1)
        tau = t - self.t0[seg]
        w = self.rates[seg]
        a = self.a0[seg] + w * tau[..., None]
        return a[..., 0], a[..., 1], w[..., 0], w[..., 1]

    def c_rb(self, t: float) -> np.ndarray:
        i, o, _, _ = self.angles(np.array([t]))
        return gimbal_dcm(float(i[0]), float(o[0]))


def _c_br(inner: np.ndarray, outer: np.ndarray) -> np.ndarray:
    """C_b^r = R_y(-inner) R_x(-outer), stacked (..., 3, 3)."""
    ci, si, co, so = np.cos(inner), np.sin(inner), np.cos(outer), np.sin(outer)
    z = np.zeros_like(ci)
    o = np.ones_like(ci)
    ry = np.stack([np.stack([ci, z, -si], -1), np.stack([z, o, z], -1),
                   np.stack([si, z, ci], -1)], -2)
    rx = np.stack([np.stack([o, z, z], -1), np.stack([z, co, so], -1),
                   np.stack([z, -so, co], -1)], -2)
    return ry @ rx


def gimbal_increments(motion: GimbalMotion, c_bn: np.ndarray, lat_rad: float,
                      height_m: float, n: int, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """Increments of the IMU on the gimbal, on a static base with attitude C_b^n."""
    dt = 1.0 / rate_hz
    k = np.arange(n)[:, None]
    t = (k + 0.5 + 0.5 * _GL_X[None, :]) * dt          # (n, 4) nodes
    inner, outer, w1, w2 = motion.angles(t)
    c_br = _c_br(inner, outer)                          # (n, 4, 3, 3)
    wie_b = c_bn.T @ earth_rate_n(lat_rad)
    f_b = c_bn.T @ (-gravity_n(lat_rad, height_m))
    w_r = c_br @ wie_b + np.stack([w2 * np.cos(inner), w1, w2 * np.sin(inner)], -1)
    f_r = c_br @ f_b
    wq = 0.5 * dt * _GL_W
    return np.einsum("j,njk->nk", wq, w_r), np.einsum("j,njk->nk", wq, f_r)


def true_c_rn(motion: GimbalMotion, c_bn: np.ndarray, t: float) -> np.ndarray:
    """C_r^n = C_b^n C_r^b(t)."""
    return c_bn @ motion.c_rb(t)

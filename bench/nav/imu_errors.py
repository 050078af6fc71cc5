"""The IMU error model of paper Table 2, applied to and compensated from increments.

Gyro:  w_meas = (I + dK_G + dG) w_true + eps
Accel: f_meas = (I + dK_A + dA) f_true + grad

``dG[i, j]`` couples true axis j into measured axis i. The six gyro misalignments are
ordered (xy, xz, yx, yz, zx, zy) everywhere in the project; the three accelerometer
misalignments are (yx, zx, zy): the accelerometer triad defines the r frame.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from bench.nav.attitude import ARCSEC
from bench.nav.earth import UG_MPS2

DEG_H = np.pi / 180.0 / 3600.0  # rad/s per deg/h
PPM = 1e-6

GYRO_MISALIGNMENT_KEYS = ("xy", "xz", "yx", "yz", "zx", "zy")
ACCEL_MISALIGNMENT_KEYS = ("yx", "zx", "zy")
AXIS_KEYS = ("x", "y", "z")
_INDEX = {"x": 0, "y": 1, "z": 2}


def misalignment_matrix(values_arcsec: np.ndarray, keys: tuple[str, ...]) -> np.ndarray:
    """Off-diagonal matrix (rad) from misalignments in arcsec, ``keys[k] = 'ij'``."""
    m = np.zeros((3, 3))
    for value, key in zip(values_arcsec, keys):
        m[_INDEX[key[0]], _INDEX[key[1]]] = value * ARCSEC
    return m


@dataclass
class ImuErrors:
    """Deterministic sensor errors, in report units (ppm, arcsec, deg/h, ug)."""

    gyro_scale_factor_ppm: np.ndarray = field(default_factory=lambda: np.zeros(3))
    gyro_misalignment_arcsec: np.ndarray = field(default_factory=lambda: np.zeros(6))
    gyro_drift_deg_h: np.ndarray = field(default_factory=lambda: np.zeros(3))
    accel_bias_ug: np.ndarray = field(default_factory=lambda: np.zeros(3))
    accel_scale_factor_ppm: np.ndarray = field(default_factory=lambda: np.zeros(3))
    accel_misalignment_arcsec: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        for name, size in (("gyro_scale_factor_ppm", 3), ("gyro_misalignment_arcsec", 6),
                           ("gyro_drift_deg_h", 3), ("accel_bias_ug", 3),
                           ("accel_scale_factor_ppm", 3), ("accel_misalignment_arcsec", 3)):
            value = np.asarray(getattr(self, name), dtype=float).reshape(-1)
            if value.shape != (size,):
                raise ValueError(f"{name} needs {size} values, got {value.size}")
            if not np.all(np.isfinite(value)):
                raise ValueError(f"{name} must be finite, got {value.tolist()}")
            setattr(self, name, value)

    @classmethod
    def from_config(cls, cfg: dict) -> ImuErrors:
        """From the ``[sim.imu_errors]`` table of cli.md (dicts keyed xy.. or lists)."""
        def vec(key: str, keys: tuple[str, ...]) -> np.ndarray:
            v = cfg.get(key, [0.0] * len(keys))
            if isinstance(v, dict):
                unknown = set(v) - set(keys)
                if unknown:
                    raise ValueError(f"{key}: unknown component(s) {sorted(unknown)}, "
                                     f"expected {list(keys)}")
                return np.array([float(v.get(k, 0.0)) for k in keys])
            return np.asarray(v, dtype=float)
        return cls(
            gyro_scale_factor_ppm=vec("gyro_scale_factor_ppm", AXIS_KEYS),
            gyro_misalignment_arcsec=vec("gyro_misalignment_arcsec", GYRO_MISALIGNMENT_KEYS),
            gyro_drift_deg_h=vec("gyro_drift_deg_h", AXIS_KEYS),
            accel_bias_ug=vec("accel_bias_ug", AXIS_KEYS),
            accel_scale_factor_ppm=vec("accel_scale_factor_ppm", AXIS_KEYS),
            accel_misalignment_arcsec=vec("accel_misalignment_arcsec", ACCEL_MISALIGNMENT_KEYS),
        )

    def gyro_matrix(self) -> np.ndarray:
        """I + dK_G + dG."""
        return (np.eye(3) + np.diag(self.gyro_scale_factor_ppm * PPM)
                + misalignment_matrix(self.gyro_misalignment_arcsec, GYRO_MISALIGNMENT_KEYS))

    def accel_matrix(self) -> np.ndarray:
        """I + dK_A + dA."""
        return (np.eye(3) + np.diag(self.accel_scale_factor_ppm * PPM)
                + misalignment_matrix(self.accel_misalignment_arcsec, ACCEL_MISALIGNMENT_KEYS))

    def gyro_drift_rad_s(self) -> np.ndarray:
        return self.gyro_drift_deg_h * DEG_H

    def accel_bias_mps2(self) -> np.ndarray:
        return self.accel_bias_ug * UG_MPS2

    def apply(self, dtheta_rad: np.ndarray, dv_mps: np.ndarray,
              dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """True increments (n, 3) -> measured increments, deterministic errors only."""
        gyro = dtheta_rad @ self.gyro_matrix().T + self.gyro_drift_rad_s() * dt_s
        accel = dv_mps @ self.accel_matrix().T + self.accel_bias_mps2() * dt_s
        return gyro, accel

    def compensate(self, dtheta_rad: np.ndarray, dv_mps: np.ndarray,
                   dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """The inverse of :meth:`apply`."""
        return self.compensator(dt_s)(dtheta_rad, dv_mps)

    def compensator(self, dt_s: float) -> Callable[[np.ndarray, np.ndarray],
                                                   tuple[np.ndarray, np.ndarray]]:
        """:meth:`compensate` of these errors at ``dt_s``, with the 3x3 matrices inverted
        here, once: a product over each block, several times quicker than a solve with
        n right sides (a navigation compensates block after block with the same errors)."""
        gyro_offset = self.gyro_drift_rad_s() * dt_s
        accel_offset = self.accel_bias_mps2() * dt_s
        gyro_inv_t = np.linalg.inv(self.gyro_matrix()).T
        accel_inv_t = np.linalg.inv(self.accel_matrix()).T

        def compensate(dtheta_rad: np.ndarray,
                       dv_mps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            return (dtheta_rad - gyro_offset) @ gyro_inv_t, (dv_mps - accel_offset) @ accel_inv_t
        return compensate

    def to_dict(self) -> dict:
        """Report form, keyed as in result.json."""
        return {
            "accel_bias_ug": dict(zip(AXIS_KEYS, self.accel_bias_ug.tolist())),
            "accel_scale_factor_ppm": dict(zip(AXIS_KEYS, self.accel_scale_factor_ppm.tolist())),
            "accel_misalignment_arcsec": dict(zip(ACCEL_MISALIGNMENT_KEYS,
                                                  self.accel_misalignment_arcsec.tolist())),
            "gyro_drift_deg_h": dict(zip(AXIS_KEYS, self.gyro_drift_deg_h.tolist())),
            "gyro_scale_factor_ppm": dict(zip(AXIS_KEYS, self.gyro_scale_factor_ppm.tolist())),
            "gyro_misalignment_arcsec": dict(zip(GYRO_MISALIGNMENT_KEYS,
                                                 self.gyro_misalignment_arcsec.tolist())),
        }


PAPER_ERRORS = ImuErrors(
    gyro_scale_factor_ppm=np.array([80.0, -95.0, -120.0]),
    gyro_misalignment_arcsec=np.array([15.0, 18.0, -30.0, 20.0, 25.0, -15.0]),
    gyro_drift_deg_h=np.array([0.02, 0.01, -0.015]),
    accel_bias_ug=np.array([80.0, 95.0, 70.0]),
    accel_scale_factor_ppm=np.array([68.0, -75.0, 100.0]),
    accel_misalignment_arcsec=np.array([2.0, 10.0, -12.0]),
)
"""Paper Table 2, with the gyro misalignments of Table 4's truth column (method.md)."""

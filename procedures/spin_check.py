"""Spin check: a short wiring check of the table and the IMU together.

Turns the inner axis, then the outer axis, by ``turn_deg`` each, and integrates the gyro
increments into the total rotation of the sensor block. At rest the result should be
the gimbal rotation ``C_r^b(end)`` (Earth rate adds about 15 deg/h times the duration):
a swapped axis, a wrong sign or a dead gyro shows at once. It is also the bench's
quick procedure for exercising the runner end to end in seconds.
"""

from __future__ import annotations

import math

import numpy as np

from bench.contracts import ChainHooks
from bench.nav.attitude import DEG, dcm_to_rotvec, gimbal_dcm, quat_to_dcm
from bench.path import Path, Step
from drivers.imu.base import ImuBatch
from drivers.table.base import Axis

NAME = "spin-check"
DESCRIPTION = "turn the inner then the outer axis and check the gyros saw the same rotation"
SETTINGS = {
    "turn_deg": (90.0, (-720.0, 720.0), "turn of each axis"),
    "rate_deg_s": (30.0, (0.1, 1000.0), "turn rate"),
    "accel_deg_s2": (30.0, (0.1, 1000.0), "turn acceleration"),
    "dwell_s": (1.0, (0.0, 3600.0), "rest before, between and after the turns"),
    "repeats": (1, (1, 1000), "inner/outer turn pairs, alternating in sign"),
}


def _settings(cfg: dict) -> dict:
    own = {k: v[0] for k, v in SETTINGS.items()}
    own.update(cfg.get("procedure", {}).get(NAME, {}))
    return own


def build_path(cfg: dict) -> Path:
    """Dwell, inner turn, dwell, outer turn, dwell (repeated with alternating sign)."""
    s = _settings(cfg)
    rate, acc, dwell = s["rate_deg_s"], s["accel_deg_s2"], s["dwell_s"]
    steps: list[Step] = []
    phases: list[tuple[float, float, str]] = []
    t = dwell
    for i in range(int(s["repeats"])):
        turn = s["turn_deg"] * (1 if i % 2 == 0 else -1)
        for axis, label in ((Axis.INNER, "inner turn"), (Axis.OUTER, "outer turn")):
            step = Step(t, axis, "move_by", turn, rate, acc)
            steps.append(step)
            end = t + step.duration_s()
            phases.append((t, end, label))
            t = end + dwell
    return Path(NAME, t, steps, phases)


class Chain(ChainHooks):
    """Integrates the gyro increments into the sensor block's total rotation."""

    def __init__(self, cfg: dict) -> None:
        self.path = build_path(cfg)
        self._q = np.array([1.0, 0.0, 0.0, 0.0])
        self._samples = 0
        self._time_s = 0.0

    def feed(self, batch: ImuBatch) -> None:
        q0, q1, q2, q3 = (float(x) for x in self._q)
        for dx, dy, dz in batch.dtheta_rad.tolist():
            a = math.sqrt(dx * dx + dy * dy + dz * dz)
            s = 0.5 - a * a / 48.0 if a < 1e-8 else math.sin(0.5 * a) / a
            c, x, y, z = math.cos(0.5 * a), s * dx, s * dy, s * dz
            q0, q1, q2, q3 = (q0 * c - q1 * x - q2 * y - q3 * z,
                              q0 * x + q1 * c + q2 * z - q3 * y,
                              q0 * y - q1 * z + q2 * c + q3 * x,
                              q0 * z + q1 * y - q2 * x + q3 * c)
        self._q = np.array([q0, q1, q2, q3])
        self._samples += len(batch)
        if len(batch):
            self._time_s = float(batch.time_s[-1])

    def _phase(self) -> str:
        for start, end, label in self.path.phases:
            if start <= self._time_s < end:
                return label
        return "dwell"

    def live(self) -> dict:
        angle = math.degrees(float(np.linalg.norm(dcm_to_rotvec(quat_to_dcm(self._q)))))
        return {"phase": self._phase(), "time_s": self._time_s,
                "values": {"rotation_deg": angle}, "sigma": {}}

    def result(self) -> dict:
        rotvec = dcm_to_rotvec(quat_to_dcm(self._q)) / DEG
        inner, outer = self.path.final_angles_deg()
        expected = dcm_to_rotvec(gimbal_dcm(inner * DEG, outer * DEG)) / DEG
        return {"spin_check": {
            "samples": self._samples,
            "rotation_vector_deg": dict(zip("xyz", rotvec.tolist())),
            "expected_rotation_vector_deg": dict(zip("xyz", expected.tolist())),
            "max_abs_difference_deg": float(np.max(np.abs(rotvec - expected))),
        }}


def make_chain(cfg: dict) -> Chain:
    return Chain(cfg)


def process(batch: ImuBatch, cfg: dict) -> dict:
    chain = make_chain(cfg)
    chain.feed(batch)
    return chain.result()

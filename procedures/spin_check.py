"""Spin check: a short wiring check of the table and the IMU together, and its verdict.

Turns the inner axis, then the outer axis, by ``turn_deg`` each (repeated with
alternating sign), with a rest before, between and after the turns. Each turn is about
one gimbal axis, fixed in the sensor frame while it turns, so the gyro increments summed
from the end of one rest to the end of the next are that axis times the turn angle:
inner, r's y; outer, b's x seen from r at the inner angle of the moment (C_r^b of
conventions.md). Earth rate adds about 15 deg/h over the few seconds.

The chain judges each turn at the end of the rest that follows it: a measured rotation
vector that differs from the commanded one by more than ``TOLERANCE_DEG`` on any gyro
axis (a swapped axis, a wrong sign, a dead gyro, a wrong table axis) raises
``RotationMismatch`` (exit 4) naming the turn, the gyro axis and the difference, and the
runner stops the table. The outer turns' expected direction takes the table's start as
its zero (the simulated table starts there; home a real one first: ``bench table home``).
It is also the bench's quick procedure for exercising the runner end to end in seconds.
"""

from __future__ import annotations

import math

import numpy as np

from bench import pathfile
from bench.contracts import ChainHooks
from bench.errors import EXIT_FAULT, BenchError
from bench.nav.attitude import DEG, dcm_to_rotvec, gimbal_dcm, quat_to_dcm, rot_y
from bench.path import Path, Step
from bench.settings import of
from bench.settings.procedures import SpinCheck as SpinCheckSettings
from drivers.imu.base import ImuBatch
from drivers.table.base import Axis

NAME = "spin-check"
DESCRIPTION = "turn the inner then the outer axis and check the gyros saw the same rotation"
SETTINGS = SpinCheckSettings  # [procedure.spin-check]
PATH_FILE = "spin-check.toml"
PATH_KEYS = ("turn_deg", "rate_deg_s", "accel_deg_s2", "dwell_s", "repeats")


def _settings(cfg: object) -> SpinCheckSettings:
    return of(cfg).procedure.spin_check


def build_path(cfg: object) -> Path:
    """The path file, the shipped file, or the generator (``generate_path``)."""
    return pathfile.path_for(cfg, NAME, PATH_FILE, generate_path,
                             {k: SETTINGS.model_fields[k].default for k in PATH_KEYS})


def generate_path(cfg: object) -> Path:
    """Dwell, inner turn, dwell, outer turn, dwell (repeated with alternating sign)."""
    s = _settings(cfg)
    rate, acc, dwell = s.rate_deg_s, s.accel_deg_s2, s.dwell_s
    steps: list[Step] = []
    phases: list[tuple[float, float, str]] = []
    t = dwell
    for i in range(s.repeats):
        turn = s.turn_deg * (1 if i % 2 == 0 else -1)
        for axis, label in ((Axis.INNER, "inner turn"), (Axis.OUTER, "outer turn")):
            step = Step(t, axis, "move_by", turn, rate, acc)
            steps.append(step)
            end = t + step.duration_s()
            phases.append((t, end, label))
            t = end + dwell
    return Path(NAME, t, steps, phases)


TOLERANCE_DEG = 1.0  # largest difference per gyro axis between measured and commanded turn


class RotationMismatch(BenchError):
    """The gyros saw a rotation other than the table's: a wiring fault of the bench."""

    exit_code = EXIT_FAULT


def turn_checks(path: Path) -> list[tuple[float, str, np.ndarray]]:
    """Per turn: the IMU time it is judged at (the end of the rest after it: the next
    turn's start, or the path's end), its label and the rotation vector it should give
    in the sensor frame, rad (from the ideal angles, the table starting at zero)."""
    steps = sorted(path.steps, key=lambda st: st.at_s)
    inner_deg = 0.0
    out = []
    for i, st in enumerate(steps):
        distance = st.value_deg if st.command == "move_by" else st.value_deg - (
            inner_deg if st.axis == Axis.INNER else 0.0)
        if st.axis == Axis.INNER:
            axis_r = np.array([0.0, 1.0, 0.0])
            inner_deg += distance
        else:
            axis_r = rot_y(inner_deg * DEG).T @ np.array([1.0, 0.0, 0.0])
        at_s = steps[i + 1].at_s if i + 1 < len(steps) else path.duration_s
        name = "inner" if st.axis == Axis.INNER else "outer"
        out.append((at_s, f"turn {i + 1} ({name} axis, {distance:+g} deg)",
                    axis_r * distance * DEG))
    return out


class Chain(ChainHooks):
    """Integrates the gyro increments into the sensor block's total rotation, and judges
    each turn's summed increments against the commanded turn."""

    def __init__(self, cfg: dict, tolerance_deg: float = TOLERANCE_DEG) -> None:
        self.path = build_path(cfg)
        self.tolerance_deg = float(tolerance_deg)
        self._checks = turn_checks(self.path)
        self.turns: list[dict] = []  # the judged turns, in order
        self._sum = np.zeros(3)  # gyro increments since the last judged turn, rad
        self._q = np.array([1.0, 0.0, 0.0, 0.0])
        self._samples = 0
        self._time_s = 0.0

    def feed(self, batch: ImuBatch) -> None:
        q0, q1, q2, q3 = (float(x) for x in self._q)
        dt = 1.0 / float(batch.rate_hz)
        times = batch.time_s.tolist()
        sx, sy, sz = (float(x) for x in self._sum)
        fed_before = self._samples
        for k, (dx, dy, dz) in enumerate(batch.dtheta_rad.tolist()):
            a = math.sqrt(dx * dx + dy * dy + dz * dz)
            s = 0.5 - a * a / 48.0 if a < 1e-8 else math.sin(0.5 * a) / a
            c, x, y, z = math.cos(0.5 * a), s * dx, s * dy, s * dz
            q0, q1, q2, q3 = (q0 * c - q1 * x - q2 * y - q3 * z,
                              q0 * x + q1 * c + q2 * z - q3 * y,
                              q0 * y - q1 * z + q2 * c + q3 * x,
                              q0 * z + q1 * y - q2 * x + q3 * c)
            sx, sy, sz = sx + dx, sy + dy, sz + dz
            # the last sample ending at or before the check time closes the turn
            if len(self.turns) < len(self._checks) and \
                    times[k] > self._checks[len(self.turns)][0] - dt + 1e-9:
                self._q = np.array([q0, q1, q2, q3])  # the state so far, if it raises
                self._samples, self._time_s = fed_before + k + 1, times[k]
                self._sum = np.zeros(3)
                self._judge(np.array([sx, sy, sz]), times[k])  # raises on a mismatch
                sx = sy = sz = 0.0
        self._q = np.array([q0, q1, q2, q3])
        self._sum = np.array([sx, sy, sz])
        self._samples = fed_before + len(batch)
        if len(batch):
            self._time_s = float(times[-1])

    def _judge(self, measured_rad: np.ndarray, t_s: float) -> None:
        _, label, expected_rad = self._checks[len(self.turns)]
        diff_deg = (measured_rad - expected_rad) / DEG
        worst = int(np.argmax(np.abs(diff_deg)))
        self.turns.append({
            "turn": label,
            "measured_deg": dict(zip("xyz", (measured_rad / DEG).tolist())),
            "expected_deg": dict(zip("xyz", (expected_rad / DEG).tolist())),
            "max_abs_difference_deg": float(abs(diff_deg[worst])),
        })
        if abs(diff_deg[worst]) > self.tolerance_deg:
            m, e = measured_rad / DEG, expected_rad / DEG
            raise RotationMismatch(
                f"spin-check {label}: gyro {'xyz'[worst]} saw {m[worst]:+.3f} deg where the "
                f"table turned it {e[worst]:+.3f} deg (difference {diff_deg[worst]:+.3f} "
                f"deg, tolerance {self.tolerance_deg:g} deg; gyros x y z saw "
                f"{m[0]:+.2f} {m[1]:+.2f} {m[2]:+.2f} deg, expected {e[0]:+.2f} "
                f"{e[1]:+.2f} {e[2]:+.2f}) at IMU time {t_s:.3f} s: a swapped or "
                f"reversed gyro axis, a dead gyro or a table axis wired wrong")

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
        within = all(t["max_abs_difference_deg"] <= self.tolerance_deg for t in self.turns)
        return {"spin_check": {
            "samples": self._samples,
            "rotation_vector_deg": dict(zip("xyz", rotvec.tolist())),
            "expected_rotation_vector_deg": dict(zip("xyz", expected.tolist())),
            "max_abs_difference_deg": float(np.max(np.abs(rotvec - expected))),
            "turns": self.turns,
            "tolerance_deg": self.tolerance_deg,
            "passed": bool(within and len(self.turns) == len(self._checks)),
        }}


def make_chain(cfg: dict) -> Chain:
    return Chain(cfg)

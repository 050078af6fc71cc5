"""The rotation paths of the two alignment procedures, as checkable ``Path`` data.

- ``self_calibration_path``: 615 s. 350 s of calibration rotations on both axes (the
  i0 coarse alignment runs during its first part), then 265 s of continuous
  forward/reverse rotation about the azimuth (inner) axis for fine alignment. It ends at
  gimbal angles (0, 0), at rest, so the final IMU attitude equals the base attitude.
- ``rotation_alignment_path``: the 600 s baseline of continuous forward/reverse azimuth
  rotation.

Design of the calibration part (method.md "Observability"): a gyro scale factor dKg_i
shows as a tilt (hence a velocity error through f^n x phi) when the IMU turns about
axis i while that axis is horizontal; a misalignment dKg_ij (true axis j sensed on
axis i) shows when the IMU turns about j, and its "1 - cos" part only survives when the
turn stops at 90 or 180 deg rather than a full turn. So the calibration part is a
sequence of 90, 180 and 360 deg turns about each of the three IMU axes, each axis turned
while horizontal and in both directions, with dwells between turns at attitudes that
put each accelerometer axis up or down in turn (that separates the accelerometer
biases from the tilt). The turn list is ``CALIBRATION_TURNS``; its dwells are stretched
evenly so that the part lasts exactly ``calibration_s``.

Settings are ``[procedure.self-calibration]`` and ``[procedure.rotation-alignment]`` of the
settings schema (bench/settings/procedures.py, docs/config.md).
"""

from __future__ import annotations

from bench.errors import ConfigError
from bench.nav import trapezoid
from bench.nav.trapezoid import move_duration_s
from bench.path import Path, Step
from bench.settings import of
from bench.settings.procedures import RotationAlignment, SelfCalibration
from drivers.table.base import Axis

SELF_CALIBRATION = "self-calibration"
ROTATION_ALIGNMENT = "rotation-alignment"

# (axis, turn in deg). Angles are relative; the list returns both gimbals to 0.
# Gimbal geometry (conventions.md): C_r^b = R_x(outer) R_y(inner); the inner axis is
# r's y; the outer axis is b's x, which is r's x at inner 0 and r's -z at inner 90.
I, O = Axis.INNER, Axis.OUTER
CALIBRATION_TURNS: tuple[tuple[Axis, float], ...] = (
    # y up: azimuth turns, x and z swap ends (accel x/z biases, dKgxy, dKgzy)
    (I, 180.0), (I, -180.0),
    # outer turns about r's x while x is horizontal (~north): dKgx, dKgyx, dKgzx;
    # outer 0 -> 90 -> 270 -> 90 -> 0, so y and z point up and down in turn
    (O, 90.0), (O, 180.0), (O, -180.0), (O, -90.0),
    # outer 90: y horizontal (~east), z down. Turns about y: dKgy, dKgxy, dKgzy
    (O, 90.0), (I, 180.0), (I, -360.0), (I, 180.0),
    # inner 90 at outer 90: r's z along b's x, x up. Outer turns about r's z: dKgz,
    # dKgxz, dKgyz; outer 90 -> -90 -> 270 -> 90
    (I, 90.0), (O, -180.0), (O, 360.0), (O, -180.0),
    # home: outer 0 (y up, z along b's x), then inner 0
    (O, -90.0), (I, -90.0),
)
del I, O

def _settings(cfg: object, name: str) -> SelfCalibration | RotationAlignment:
    """The validated ``[procedure.<name>]`` of the run (bench.settings.procedures)."""
    own = of(cfg).procedure_settings(name)
    assert isinstance(own, SelfCalibration | RotationAlignment), name
    return own


def _rate_for(distance_deg: float, duration_s: float, accel_deg_s2: float) -> float:
    """Cruise rate at which a rest-to-rest move of distance takes exactly duration."""
    try:
        return trapezoid.cruise_rate_deg_s(distance_deg, duration_s, accel_deg_s2)
    except ValueError:
        d, a = abs(distance_deg), accel_deg_s2
        raise ConfigError(f"a {d:g} deg turn cannot fit in {duration_s:g} s at {a:g} "
                          f"deg/s^2: needs at least {trapezoid.min_duration_s(d, a):g} s") from None


def _back_and_forth(t0_s: float, duration_s: float, turns: int, turn_deg: float,
                    accel_deg_s2: float, gap_s: float = 0.0) -> list[Step]:
    """``turns`` azimuth turns +, -, +, ... filling [t0, t0+duration], each followed by a
    rest of ``gap_s``: the slack that absorbs command latency and settling on a real
    table (and the simulated IMU's lead), so a late turn never delays the next one and
    the path ends at rest."""
    if turns < 2 or turns % 2:
        raise ConfigError(f"forward/reverse rotation needs an even number of turns >= 2, "
                          f"got {turns}")
    each_s = duration_s / turns
    if gap_s >= each_s:
        raise ConfigError(f"a rest of {gap_s:g} s leaves no time for a turn in "
                          f"{each_s:g} s")
    # a hair below the exact fit so float rounding never overlaps the next turn
    rate = _rate_for(turn_deg, (each_s - gap_s) * (1.0 - 1e-9), accel_deg_s2)
    return [Step(t0_s + k * each_s, Axis.INNER, "move_by", turn_deg * (1 if k % 2 == 0 else -1),
                 rate, accel_deg_s2) for k in range(turns)]


def calibration_steps(turns: tuple[tuple[Axis, float], ...], start_s: float, end_s: float,
                      rate_deg_s: float, accel_deg_s2: float,
                      initial_dwell_s: float) -> list[Step]:
    """Turns one after another, separated by equal dwells, filling [start, end]."""
    moving_s = sum(move_duration_s(d, rate_deg_s, accel_deg_s2) for _, d in turns)
    dwell_s = (end_s - start_s - initial_dwell_s - moving_s) / len(turns)
    if dwell_s < 0:
        raise ConfigError(f"the calibration turns take {moving_s + initial_dwell_s:g} s at "
                          f"{rate_deg_s:g} deg/s, more than the {end_s - start_s:g} s allowed")
    steps, t = [], start_s + initial_dwell_s
    for axis, d in turns:
        steps.append(Step(t, axis, "move_by", d, rate_deg_s, accel_deg_s2))
        t += move_duration_s(d, rate_deg_s, accel_deg_s2) + dwell_s
    return steps


def self_calibration_path(cfg: object = None) -> Path:
    """The 615 s self-calibration + fine-alignment path (phases calibration, fine-alignment)."""
    s = _settings(cfg, SELF_CALIBRATION)
    assert isinstance(s, SelfCalibration)
    cal_s, fine_s = s.calibration_s, s.fine_alignment_s
    steps = calibration_steps(CALIBRATION_TURNS, 0.0, cal_s, s.calibration_rate_deg_s,
                              s.calibration_accel_deg_s2, s.initial_dwell_s)
    steps += _back_and_forth(cal_s, fine_s, s.fine_turns, s.fine_turn_deg,
                             s.fine_accel_deg_s2, s.fine_gap_s)
    return Path(SELF_CALIBRATION, cal_s + fine_s, steps,
                phases=[(0.0, cal_s, "calibration"),
                        (cal_s, cal_s + fine_s, "fine-alignment")])


def rotation_alignment_path(cfg: object = None) -> Path:
    """The 600 s continuous forward/reverse azimuth rotation baseline (phase fine-alignment)."""
    s = _settings(cfg, ROTATION_ALIGNMENT)
    assert isinstance(s, RotationAlignment)
    steps = _back_and_forth(0.0, s.duration_s, s.turns, s.turn_deg, s.accel_deg_s2, s.gap_s)
    return Path(ROTATION_ALIGNMENT, s.duration_s, steps,
                phases=[(0.0, s.duration_s, "fine-alignment")])


PATHS = {SELF_CALIBRATION: self_calibration_path, ROTATION_ALIGNMENT: rotation_alignment_path}

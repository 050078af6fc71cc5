"""The ``[procedure.<name>]`` sections: each procedure's settings, declared here once.

They live in the schema package rather than in the procedure modules so that loading a
config never imports a procedure (drivers read settings too, and must not depend on
procedures). A procedure module reads its model with
``bench.settings.of(cfg).procedure.<name>``.

The alignment filter's keys are shared by self-calibration and rotation-alignment
(:class:`AlignmentFilter`); the filter-noise keys have one spelling in every procedure:
``gyro_arw_deg_rt_h``, ``accel_vrw_ug_rt_hz``, ``zero_velocity_sigma_mps``, and the
Gauss-Markov ``gyro_bias_instability_deg_h`` / ``accel_bias_instability_ug`` /
``bias_tau_s`` as in ``[sim.noise]``.
"""

from __future__ import annotations

from typing import Literal

from pydantic import field_validator, model_validator
from pydantic_core import PydanticCustomError

from bench.settings._types import Section, key

AUTO = -1.0
_AUTO_NOTE = "-1: auto (from [sim.noise] and [sim.disturbance], or a navigation-grade " \
             "FOG on hardware)"
# the "auto" filter settings, refused between -1 and 0
AUTO_KEYS = ("zero_velocity_sigma_mps", "base_velocity_sigma_mps", "base_velocity_tau_s",
             "base_velocity_period_s", "gyro_arw_deg_rt_h", "accel_vrw_ug_rt_hz",
             "gyro_drift_rw_deg_h_rt_s", "accel_bias_rw_ug_rt_s", "bias_tau_s")


class AlignmentFilter(Section):
    """The alignment chain (procedures/chain_settings.py): coarse time, filter timing,
    noise model and priors."""

    # 305 s: t_s falls in a dwell of the calibration path, so the coarse heading of the
    # base does not depend on how late the runner started the turn before it
    coarse_s: float = key(305.0, "i0 coarse alignment time t_s", "s", ge=20.0, le=600.0)
    filter_step_samples: int = key(4, "samples per covariance propagation step", ge=1,
                                   le=50)
    measurement_rate_hz: float = key(10.0, "zero-velocity update rate", "Hz", ge=0.5,
                                     le=50.0)
    zero_velocity_sigma_mps: float = key(
        AUTO, "zero-velocity measurement white noise, 1-sigma (vibration, and sway when "
        "base_velocity_sigma_mps is 0)", "m/s", ge=AUTO, le=1.0, note=_AUTO_NOTE)
    base_velocity_sigma_mps: float = key(
        AUTO, "1-sigma of the base sway velocity (shaping states beside dV; 0: none)",
        "m/s", ge=AUTO, le=1.0, note=_AUTO_NOTE)
    base_velocity_tau_s: float = key(AUTO, "correlation time of the base sway velocity "
                                     "(of its envelope when it oscillates)",
                                     "s", ge=AUTO, le=1000.0, note=_AUTO_NOTE)
    base_velocity_period_s: float = key(
        AUTO, "centre period of the base sway (a damped second-order oscillator; 0: "
        "first-order Gauss-Markov velocity)", "s", ge=AUTO, le=1000.0, note=_AUTO_NOTE)
    innovation_gate_sigma: float = key(1000.0, "an innovation beyond this many sigma is a "
                                       "divergence", ge=5.0, le=1e6)
    gyro_arw_deg_rt_h: float = key(AUTO, "filter gyro angle random walk", "deg/sqrt(h)",
                                   ge=AUTO, le=1.0, note=_AUTO_NOTE)
    accel_vrw_ug_rt_hz: float = key(AUTO, "filter accelerometer white noise",
                                    "ug/sqrt(Hz)", ge=AUTO, le=1e4, note=_AUTO_NOTE)
    gyro_drift_rw_deg_h_rt_s: float = key(AUTO, "filter gyro drift random walk",
                                          "deg/h/sqrt(s)", ge=AUTO, le=1.0, note=_AUTO_NOTE)
    accel_bias_rw_ug_rt_s: float = key(AUTO, "filter accelerometer bias random walk",
                                       "ug/sqrt(s)", ge=AUTO, le=1e3, note=_AUTO_NOTE)
    bias_tau_s: float = key(AUTO, "correlation time of the drift and bias wander: "
                            "Gauss-Markov states driven by the two random walks above "
                            "(0: the wander is a random walk)", "s", ge=AUTO, le=1e5,
                            note=_AUTO_NOTE)
    initial_heading_sigma_deg: float = key(1.0, "coarse heading 1-sigma", "deg", ge=1e-3,
                                           le=10.0)
    initial_tilt_sigma_arcsec: float = key(120.0, "coarse tilt 1-sigma", "arcsec", ge=0.1,
                                           le=3600.0)
    initial_accel_bias_sigma_ug: float = key(150.0, "prior accelerometer bias 1-sigma",
                                             "ug", ge=0.1, le=1e4)
    initial_gyro_drift_sigma_deg_h: float = key(0.05, "prior gyro drift 1-sigma", "deg/h",
                                                ge=1e-5, le=10.0)
    initial_scale_factor_sigma_ppm: float = key(300.0, "prior scale factor 1-sigma", "ppm",
                                                ge=0.1, le=1e4)
    initial_misalignment_sigma_arcsec: float = key(60.0, "prior misalignment 1-sigma",
                                                   "arcsec", ge=0.1, le=3600.0)

    @model_validator(mode="after")
    def _auto_or_positive(self) -> AlignmentFilter:
        for name in AUTO_KEYS:
            value = getattr(self, name)
            if AUTO < value < 0.0:
                raise PydanticCustomError("auto", f"{name} = {value!r}: expected -1 (auto) "
                                          "or at least 0")
        return self


def _even_turns(value: int) -> int:
    if value % 2:
        raise PydanticCustomError("even", "expected an even number of turns >= 2 (forward "
                                  "and reverse), got {value}", {"value": value})
    return value


class SelfCalibration(AlignmentFilter):
    """self-calibration: the 615 s path (procedures/alignment_paths.py) and the chain."""

    calibration_s: float = key(350.0, "calibration part of the path", "s", gt=0.0,
                               le=3600.0)
    fine_alignment_s: float = key(265.0, "fine-alignment part of the path", "s", gt=0.0,
                                  le=3600.0)
    calibration_rate_deg_s: float = key(25.0, "rate of the calibration turns", "deg/s",
                                        gt=0.0, le=1000.0)
    calibration_accel_deg_s2: float = key(25.0, "acceleration of the calibration turns",
                                          "deg/s^2", gt=0.0, le=1000.0)
    initial_dwell_s: float = key(10.0, "rest before the first calibration turn", "s",
                                 gt=0.0, le=600.0)
    fine_turns: int = key(8, "forward/reverse azimuth turns of the fine alignment", ge=2,
                          le=1000)
    fine_turn_deg: float = key(360.0, "angle of each fine-alignment turn", "deg", gt=0.0,
                               le=3600.0)
    fine_accel_deg_s2: float = key(20.0, "acceleration of the fine-alignment turns",
                                   "deg/s^2", gt=0.0, le=1000.0)
    fine_gap_s: float = key(1.5, "rest after each fine-alignment turn", "s", gt=0.0,
                            le=600.0)

    path_file: str = key("", "rotation path from a TOML path file (docs/path-files.md); "
                         "empty: the built-in path")

    _even = field_validator("fine_turns")(_even_turns)

    @model_validator(mode="after")
    def _coarse_within_calibration(self) -> SelfCalibration:
        if self.coarse_s > self.calibration_s:
            raise PydanticCustomError(
                "coarse", f"coarse_s = {self.coarse_s:g} is longer than the calibration "
                f"part (calibration_s = {self.calibration_s:g} s)")
        return self


class RotationAlignment(AlignmentFilter):
    """rotation-alignment: the 600 s baseline path and the chain with consider states."""

    duration_s: float = key(600.0, "length of the path", "s", gt=0.0, le=3600.0)
    turns: int = key(16, "forward/reverse azimuth turns", ge=2, le=1000)
    turn_deg: float = key(360.0, "angle of each turn", "deg", gt=0.0, le=3600.0)
    accel_deg_s2: float = key(20.0, "turn acceleration", "deg/s^2", gt=0.0, le=1000.0)
    gap_s: float = key(1.5, "rest after each turn", "s", gt=0.0, le=600.0)
    uncalibrated_scale_factor_sigma_ppm: float = key(
        100.0, "1-sigma of the uncalibrated gyro and accelerometer scale factors (consider "
        "states)", "ppm", ge=0.0, le=1e4)
    uncalibrated_misalignment_sigma_arcsec: float = key(
        30.0, "1-sigma of the uncalibrated misalignments (consider states)", "arcsec",
        ge=0.0, le=3600.0)

    path_file: str = key("", "rotation path from a TOML path file (docs/path-files.md); "
                         "empty: the built-in path")

    _even = field_validator("turns")(_even_turns)


class NavTrial(Section):
    """nav-trial: an alignment, then the 16-position modulation for nav.duration_s."""

    alignment: Literal["self-calibration", "rotation-alignment", "result-dir", "truth"] = \
        key("self-calibration", "alignment run first in the same session, result-dir to "
            "start from a stored result, or truth (simulation only: the self-calibration "
            "path, then the true attitude and sensor errors)")
    alignment_dir: str = key("", "run directory whose result.json starts the navigation "
                             "(alignment = \"result-dir\")")
    truth_heading_offset_arcsec: float = key(
        0.0, "alignment = truth only: start from the true heading plus this error, to see "
        "what a heading error alone costs the navigation", "arcsec", ge=-36000.0, le=36000.0)
    turn_s: float = key(10.0, "time of each 180 deg turn", "s", ge=2.0, le=600.0)
    dwell_s: float = key(80.0, "dwell before each turn", "s", ge=0.0, le=36000.0)
    accel_deg_s2: float = key(20.0, "turn acceleration", "deg/s^2", ge=0.1, le=1000.0)
    record_s: float = key(1.0, "interval of the recorded error history", "s", ge=0.005,
                          le=600.0)
    path_file: str = key("", "one cycle of the modulation from a TOML path file "
                         "(docs/path-files.md), repeated for nav.duration_s; empty: the "
                         "built-in 16-position cycle of nav.scheme")

    @model_validator(mode="after")
    def _dir_given(self) -> NavTrial:
        if self.alignment == "result-dir" and not self.alignment_dir:
            raise PydanticCustomError("dir", "alignment_dir: a run directory is needed when "
                                      "alignment = \"result-dir\"")
        return self


class Compare(Section):
    """compare: both alignments, each followed by the same navigation trial."""

    noise_floor: bool = key(False, "also run a third leg from the simulated truth (true "
                            "attitude, true sensor errors compensated) on the "
                            "self-calibration leg's data window")


class Calibration19Pos(Section):
    """calibration-19pos: the reference 19-position systematic calibration (Table 7)."""

    turn_s: float = key(9.0, "time of each 90 deg turn", "s", ge=3.0, le=120.0)
    accel_deg_s2: float = key(20.0, "turn acceleration", "deg/s^2", ge=1.0, le=1000.0)
    first_dwell_s: float = key(70.0, "dwell before and after the first turn", "s", ge=10.0,
                               le=3600.0)
    dwell_s: float = key(20.0, "dwell before and after each other turn", "s", ge=2.0,
                         le=3600.0)
    setup_rate_deg_s: float = key(20.0, "rate of the move to the start attitude", "deg/s",
                                  ge=0.1, le=1000.0)
    gyro_arw_deg_rt_h: float = key(0.0005, "filter gyro angle random walk", "deg/sqrt(h)",
                                   ge=0.0, le=1.0)
    accel_vrw_ug_rt_hz: float = key(10.0, "filter accelerometer white noise",
                                    "ug/sqrt(Hz)", ge=0.0, le=1e4)
    zero_velocity_sigma_mps: float = key(
        AUTO, "zero-velocity measurement noise, 1-sigma: the base's velocity in the dwells",
        "m/s", ge=AUTO, le=1.0, note="-1: auto (the rms velocity of [sim.disturbance]'s "
        "vibration and sway at the lever arm, at least 1e-5; 0.002 on hardware)")
    gyro_bias_instability_deg_h: float = key(0.003, "filter gyro drift instability "
                                             "(first-order Gauss-Markov sigma)", "deg/h",
                                             ge=0.0, le=1.0)
    accel_bias_instability_ug: float = key(5.0, "filter accelerometer bias instability "
                                           "(first-order Gauss-Markov sigma)", "ug", ge=0.0,
                                           le=1e3)
    bias_tau_s: float = key(300.0, "correlation time of the bias instability", "s",
                            ge=1.0, le=1e6)
    compare_with: Literal["self-calibration", "none"] = key(
        "self-calibration", "run self-calibration on the same sensor afterwards (Table 7)")
    path_file: str = key("", "rotation path from a TOML path file (docs/path-files.md); "
                         "empty: the built-in path")

    @model_validator(mode="after")
    def _auto_or_positive(self) -> Calibration19Pos:
        value = self.zero_velocity_sigma_mps
        if value != AUTO and value < 1e-6:
            raise PydanticCustomError("auto", f"zero_velocity_sigma_mps = {value!r}: "
                                      "expected -1 (auto) or 1e-6 .. 1 m/s")
        return self


class SpinCheck(Section):
    """spin-check: turn the inner then the outer axis and compare with the gyros."""

    turn_deg: float = key(90.0, "turn of each axis", "deg", ge=-720.0, le=720.0)
    rate_deg_s: float = key(30.0, "turn rate", "deg/s", ge=0.1, le=1000.0)
    accel_deg_s2: float = key(30.0, "turn acceleration", "deg/s^2", ge=0.1, le=1000.0)
    dwell_s: float = key(1.0, "rest before, between and after the turns", "s", ge=0.0,
                         le=3600.0)
    repeats: int = key(1, "inner/outer turn pairs, alternating in sign", ge=1, le=1000)
    path_file: str = key("", "rotation path from a TOML path file (docs/path-files.md); "
                         "empty: the built-in path")


class Procedures(Section):
    """One section per procedure, named as on the command line."""

    self_calibration: SelfCalibration = key(SelfCalibration(), "", alias="self-calibration")
    rotation_alignment: RotationAlignment = key(RotationAlignment(), "",
                                                alias="rotation-alignment")
    nav_trial: NavTrial = key(NavTrial(), "", alias="nav-trial")
    compare: Compare = key(Compare(), "")
    calibration_19pos: Calibration19Pos = key(Calibration19Pos(), "",
                                              alias="calibration-19pos")
    spin_check: SpinCheck = key(SpinCheck(), "", alias="spin-check")


# keys renamed for one spelling across procedures: old name -> new name (error hints)
RENAMED = {"arw_deg_rth": "gyro_arw_deg_rt_h", "vrw_ug_rhz": "accel_vrw_ug_rt_hz",
           "zupt_sigma_mps": "zero_velocity_sigma_mps"}

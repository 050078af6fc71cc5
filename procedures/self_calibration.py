"""Self-calibrating self-alignment (method.md "The flow"): the 615 s procedure.

Coarse i0 alignment over [0, t_s] -> reverse navigation to 0 -> forward navigation with
the calibration filter until the calibration part of the path ends (350 s) -> the
estimated errors compensated, 15-state fine alignment over the forward/reverse azimuth
rotation to the end. The calibration filter carries 27 states: the paper's 18 (phi,
dV, accel bias, gyro scale factor, 6 gyro misalignments) plus gyro drift (3) and
accelerometer scale factor (3) and misalignment (3), which the truth has (Table 2) and
which would otherwise alias into the accelerometer bias and the tilt.
"""

from __future__ import annotations

from bench import pathfile
from bench.errors import ConfigError
from bench.path import Path
from bench.result import instability_label
from bench.settings import Settings, of
from bench.settings.procedures import SelfCalibration
from procedures import alignment_paths
from procedures._chain import AlignmentChain

NAME = "self-calibration"
DESCRIPTION = ("615 s self-calibrating self-alignment: i0 coarse alignment, reverse and "
               "forward navigation with a 27-state calibration filter (350 s), then "
               "15-state fine alignment")
SETTINGS = SelfCalibration  # [procedure.self-calibration]: the path's keys and the chain's
PATH_FILE = "self-calibration.toml"
PATH_KEYS = ("calibration_s", "fine_alignment_s", "calibration_rate_deg_s",
             "calibration_accel_deg_s2", "initial_dwell_s", "fine_turns", "fine_turn_deg",
             "fine_accel_deg_s2", "fine_gap_s")


def build_path(cfg: object = None) -> Path:
    """The 615 s path (calibration, then fine-alignment phases): from
    ``procedure.self-calibration.path_file``, the shipped file, or the generator when a
    path setting is changed."""
    cfg = of(cfg)
    path = pathfile.path_for(cfg, NAME, PATH_FILE, generate_path,
                             {k: SETTINGS.model_fields[k].default for k in PATH_KEYS})
    if not any(ph == "calibration" for _, _, ph in path.phases):
        raise ConfigError(f"procedure.{NAME}: path {path.name!r} has no phase named "
                          "'calibration' (where the calibration filter hands over to the "
                          f"fine alignment); its phases: {[ph for _, _, ph in path.phases]}")
    return path


def generate_path(cfg: object = None) -> Path:
    """The built-in path from its generator and the path settings of cfg."""
    return alignment_paths.self_calibration_path(cfg)


COARSE_PHASE = "coarse-alignment"


def chain_cfg(cfg: object, path: Path) -> Settings:
    """cfg with coarse_s at the end of the path's ``coarse-alignment`` phase when the path
    has one (a path file chooses where its i0 coarse alignment ends, at rest)."""
    s = of(cfg)
    ends = [b for a, b, ph in path.phases if ph == COARSE_PHASE]
    if not ends:
        return s
    own = s.procedure.self_calibration
    if own.coarse_s != SETTINGS.model_fields["coarse_s"].default:
        raise ConfigError(f"procedure.{NAME}.coarse_s is set and path {path.name!r} has a "
                          f"{COARSE_PHASE!r} phase: set one of them")
    own = own.model_copy(update={"coarse_s": ends[0]})
    return s.model_copy(update={"procedure": s.procedure.model_copy(
        update={"self_calibration": own})})


class Chain(AlignmentChain):
    """The self-calibration processing chain: feed batches, read live(), result()."""

    def __init__(self, cfg: object) -> None:
        cfg = of(cfg)
        path = build_path(cfg)
        switch_s = next(end for start, end, ph in path.phases if ph == "calibration")
        super().__init__(chain_cfg(cfg, path), NAME, calibrate=True, switch_s=switch_s,
                         path=path)
        self.bias_instants_s = (self.n_switch / self.rate_hz, self.end_s)

    def result(self) -> dict:
        """result.json groups: calibration, alignment, compensation."""
        self.finish()
        self.require_aligned()
        cal = self.calibration_result()
        # the filter follows the bias instability of the accelerometer bias and the gyro
        # drift (Gauss-Markov, or a random walk): their estimates are of the value at the
        # switch
        now = instability_label(self.n_switch / self.rate_hz)
        cal["refers_to"] = {g: now if g in ("accel_bias_ug", "gyro_drift_deg_h")
                            else "constant" for g in cal if g != "sigma"}
        return {"calibration": cal,
                "alignment": self.alignment_result(),
                "compensation": self.errors().to_dict()}


def make_chain(cfg: object) -> Chain:
    return Chain(cfg)

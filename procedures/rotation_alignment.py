"""The baseline: 600 s continuous forward/reverse rotation alignment, no calibration.

The same flow as self-calibration (i0 coarse alignment, reverse navigation, forward
navigation), with the 15-state alignment filter (phi, dV, position, accel bias, gyro
drift) throughout; scale factors and misalignments are not estimated.

On the paper scenario it is tens of arcseconds off (heading mostly from the up-axis
gyro scale factor, pitch and roll from the xy and zy misalignments): the physics of
uncalibrated errors on this path, which self-calibration removes. The filter carries the
uncalibrated scale factors, the misalignments xz, yx, yz, zx and the accelerometer errors
as Schmidt consider states (``uncalibrated_scale_factor_sigma_ppm``,
``uncalibrated_misalignment_sigma_arcsec``), so its heading 1-sigma covers the heading
error; xy and zy are left out (carried, they make heading unobservable in the linear
model), so the tilt 1-sigma does not cover the tilt error. The analysis, error group by
error group: docs/notes/rotation-alignment-baseline.md.
"""

from __future__ import annotations

from bench import pathfile
from bench.path import Path
from bench.settings import of
from bench.settings.procedures import RotationAlignment
from procedures import alignment_paths
from procedures._chain import AlignmentChain
from procedures.chain_settings import chain_settings

NAME = "rotation-alignment"
DESCRIPTION = ("600 s continuous forward/reverse azimuth rotation alignment, 15-state "
               "filter, no calibration (the paper's baseline)")
SETTINGS = RotationAlignment  # [procedure.rotation-alignment]: path, chain, consider states
PATH_KEYS = ("duration_s", "turns", "turn_deg", "accel_deg_s2", "gap_s")
PATH_FILE = "rotation-alignment.toml"


def build_path(cfg: object = None) -> Path:
    """The 600 s baseline path (path file, shipped file or generator, as self-calibration)."""
    return pathfile.path_for(of(cfg), NAME, PATH_FILE, generate_path,
                             {k: SETTINGS.model_fields[k].default for k in PATH_KEYS})


def generate_path(cfg: object = None) -> Path:
    """The built-in path from its generator and the path settings of cfg."""
    return alignment_paths.rotation_alignment_path(cfg)


class Chain(AlignmentChain):
    """The baseline chain: feed batches, read live(), result()."""

    def __init__(self, cfg: object) -> None:
        cfg = of(cfg)
        path = build_path(cfg)
        coarse_s = chain_settings(cfg, NAME).coarse_s
        super().__init__(cfg, NAME, calibrate=False, switch_s=coarse_s, path=path)

    def result(self) -> dict:
        """result.json groups: alignment, compensation (drift and accel bias only)."""
        self.finish()
        self.require_aligned()
        return {"alignment": self.alignment_result(), "compensation": self.errors().to_dict()}


def make_chain(cfg: object) -> Chain:
    return Chain(cfg)

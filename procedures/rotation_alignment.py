"""The baseline: 600 s continuous forward/reverse rotation alignment, no calibration.

The same flow as self-calibration (i0 coarse alignment, reverse navigation, forward
navigation), with the 15-state alignment filter (phi, dV, position, accel bias, gyro
drift) throughout; scale factors and misalignments are not estimated.

Why the baseline is 38" off in heading and 15" in pitch and roll (scenario ``paper``;
the paper's baseline: 6.6", 2.6", 1.5"). Isolated by running it on the World with one
error group at a time (errors in arcsec, heading / pitch / roll):

    all errors                        -37.6  15.3  14.7
    gyro misalignment only             -3.9  15.0  15.0  (xy only: 0 / 15.00 / 0;
                                                          zy only: 0 / 0 / 15.00)
    gyro scale factor only            -33.5   0.2  -0.3  (y only -38.7, x -11.2, z +16.3)
    gyro drift only                    -0.2   0.0   0.0
    accelerometer errors only           0.0   0.1   0.1

It is the physics of uncalibrated errors on this path, not a chain defect:

- Heading, the up-axis scale factor dKgy = -95 ppm. Each 360 deg turn about the up axis
  adds dKgy * 360 deg = 123" of heading error, the reverse turn takes it back: a
  triangle wave between 0 and 123" whose mean is dKgy * 180 deg = 62". Gyrocompassing
  sees heading only through its slow effect on the tilt, i.e. it estimates the mean
  of the wave, and corrects by it; at the end (gimbal back at 0, where the true
  accumulated error is 0) that correction is the error left: hand estimate up to 62",
  measured 38.7" (the filter's memory weights the last, falling half-turns).
- Pitch and roll, the misalignments dKgxy = 15" and dKgzy = -15": turning about y at w
  makes the x and z gyros sense dKgxy w and dKgzy w, a horizontal rate error turning with
  the IMU. Its integral is a circle of radius |dKg| whose centre is offset by |dKg| from
  the start; the filter tracks the tilt's mean, so it ends off by the offset: hand
  estimate 15.0" and 15.0", measured 15.00" and 15.00".

Honest 1-sigma: the filter carries the uncalibrated gyro scale factors, the gyro
misalignments xz, yx, yz, zx and the accelerometer scale factors and misalignments as
Schmidt "consider" states (covariance and correlations, no gain; priors
``uncalibrated_scale_factor_sigma_ppm`` = 100 and ``uncalibrated_misalignment_sigma_arcsec``
= 30). Its heading 1-sigma is then 59" against the 38" error (it was 1.6" without them,
a 35x understatement). The tilt 1-sigma (0.3", 0.4") still understates the 15" tilt
error: carried as consider states, dKgxy and dKgzy make heading unobservable in the
filter's linear model (its heading 1-sigma grows to ~3000"), so they are left out, and
the tilt 1-sigma does not include them. That part of the baseline's error is the
unmodelled misalignment, and self-calibration is what removes it.
"""

from __future__ import annotations

from bench.path import Path
from drivers.imu.base import ImuBatch
from procedures import alignment_paths
from procedures._chain import BASELINE_SETTINGS, CHAIN_SETTINGS, AlignmentChain
from procedures.self_calibration import _path_cfg

NAME = "rotation-alignment"
DESCRIPTION = ("600 s continuous forward/reverse azimuth rotation alignment, 15-state "
               "filter, no calibration (the paper's baseline)")
_PATH_KEYS = tuple(alignment_paths.DEFAULTS[alignment_paths.ROTATION_ALIGNMENT])
SETTINGS: dict[str, tuple] = {
    **{k: (v, (1e-6, 1e6), "path setting (procedures/alignment_paths.py)")
       for k, v in alignment_paths.DEFAULTS[alignment_paths.ROTATION_ALIGNMENT].items()},
    **CHAIN_SETTINGS,
    **BASELINE_SETTINGS,
}


def build_path(cfg: dict | None = None) -> Path:
    """The 600 s baseline path."""
    return alignment_paths.rotation_alignment_path(_path_cfg(cfg or {}, NAME, _PATH_KEYS,
                                                              SETTINGS))


class Chain(AlignmentChain):
    """The baseline chain: feed batches, read live(), result()."""

    def __init__(self, cfg: dict) -> None:
        path = build_path(cfg)
        coarse_s = float(AlignmentChain.settings_for(cfg, NAME)["coarse_s"])
        super().__init__(cfg, NAME, calibrate=False, switch_s=coarse_s, path=path)

    def result(self) -> dict:
        """result.json groups: alignment, compensation (drift and accel bias only)."""
        self.finish()
        self.require_aligned()
        return {"alignment": self.alignment_result(), "compensation": self.errors().to_dict()}


def make_chain(cfg: dict) -> Chain:
    return Chain(cfg)


def process(batch: ImuBatch, cfg: dict) -> dict:
    """Feed everything at once and return the result."""
    chain = Chain(cfg)
    chain.feed(batch)
    return chain.result()

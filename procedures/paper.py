"""The 2019 paper's published figures that the bench's procedures are judged against
(method.md): the largest self-calibration residuals of Table 4, and the alignment
accuracy of Table 5 (the paper's 0.48", 0.65" and 0.22", rounded up to the targets)."""

from __future__ import annotations

# Table 4: the largest residual of each calibrated group, in the group's unit
TABLE4 = {"accel_bias_ug": 0.749, "gyro_scale_factor_ppm": 0.118,
          "gyro_misalignment_arcsec": 0.213}

# Table 5: heading, pitch and roll accuracy targets, arcsec
TABLE5_ARCSEC = {"heading_arcsec": 0.5, "pitch_arcsec": 0.7, "roll_arcsec": 0.25}

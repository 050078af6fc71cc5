"""The 600 s baseline rotation alignment, beside the self-calibration chain (Table 5)."""

from __future__ import annotations

import numpy as np
import pytest

from bench.nav.attitude import euler_difference_arcsec
from bench.simulate import resolved_cfg, run_path
from procedures import rotation_alignment as ra
from procedures import self_calibration as sc


def _errors(module, cfg):
    batch, world, c_rn = run_path(cfg, module.build_path(cfg))
    chain = module.make_chain(cfg)
    chain.feed(batch)
    res = chain.result()
    return res, np.abs(euler_difference_arcsec(chain.c_rn(), c_rn[-1]))


@pytest.mark.slow
def test_baseline_is_worse_than_self_calibration():
    cfg = resolved_cfg("paper")
    res, err = _errors(ra, cfg)
    assert "calibration" not in res and "alignment" in res
    assert abs(res["alignment"]["coarse_heading_deg"] - 1.0) < 1.0
    _, err_sc = _errors(sc, cfg)
    # uncalibrated scale factors and misalignments leave arcsec-level errors (paper
    # Table 5: heading 6.6" against 0.48"); self-calibration removes them
    assert err[0] > 5.0
    assert err[0] > 10 * err_sc[0]
    assert np.all(err_sc < err)
    # the baseline still aligns: within an arcminute
    assert np.all(err < 120.0)


def test_baseline_interface():
    assert ra.NAME == "rotation-alignment"
    assert ra.build_path({}).duration_s == pytest.approx(600.0)


_ZERO = {"accel_bias_ug": [0, 0, 0], "accel_scale_factor_ppm": [0, 0, 0],
         "accel_misalignment_arcsec": {"yx": 0, "zx": 0, "zy": 0},
         "gyro_drift_deg_h": [0, 0, 0], "gyro_scale_factor_ppm": [0, 0, 0],
         "gyro_misalignment_arcsec": {k: 0 for k in ("xy", "xz", "yx", "yz", "zx", "zy")}}


def test_baseline_tilt_error_is_the_misalignment_circle_offset():
    # a gyro misalignment dKgxy alone: the x gyro senses dKgxy * w of the azimuth turn,
    # its integral is a circle of radius |dKgxy| offset by |dKgxy| from the start; the
    # filter ends off by the offset: pitch error = dKgxy (hand estimate, docstring)
    errors = {**_ZERO, "gyro_misalignment_arcsec": {**_ZERO["gyro_misalignment_arcsec"],
                                                    "xy": 20.0}}
    _, err = _errors(ra, resolved_cfg("paper", sim={"imu_errors": errors}))
    assert err[1] == pytest.approx(20.0, abs=0.5)
    assert err[2] < 0.5 and err[0] < 2.0


def test_baseline_heading_sigma_covers_the_scale_factor_error():
    # the up-axis scale factor leaves a heading error of up to dKgy * 180 deg (the mean
    # of the triangle wave): the consider states make the 1-sigma cover it
    cfg = resolved_cfg("paper")
    res, err = _errors(ra, cfg)
    sig = res["alignment"]["sigma"]["heading_arcsec"]
    assert err[0] < 95e-6 * 180 * 3600 * 1.05
    assert err[0] < 2 * sig < 4 * 95e-6 * 180 * 3600

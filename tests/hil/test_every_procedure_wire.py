"""Every procedure end to end through the wire (`bench run <procedure> --sim`: kvh1750 on
a pty, scpi-table on loopback TCP), the way CI and a lab rehearse them. The navigation
trials are shortened to one 16-position cycle; each result is checked against the
physics it must show on the noise-free paper scenario, not only for completing.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import _forked
import pytest

from procedures import modulation

BENCH = [sys.executable, "-m", "bench", "run"]
CYCLE_S = 16 * (modulation.DEFAULT_DWELL_S + modulation.DEFAULT_TURN_S)

pytestmark = [pytest.mark.timeout(240), pytest.mark.slow]


def _run(tmp_path: Path, procedure: str, *sets: str) -> dict:
    out = tmp_path / procedure
    args = [*BENCH, procedure, "--sim", "-q", "--out", str(out)]
    for s in sets:
        args += ["--set", s]
    p = _forked.run(args, capture_output=True, text=True, timeout=200)
    assert p.returncode == 0, p.stderr[-2000:]
    res = json.loads((out / "result.json").read_text())
    assert res["status"] == "completed" and res["backend"] == "sim"
    assert (out / "report.md").stat().st_size > 0
    runs = [(res, out)]
    if procedure == "compare":  # one bench run per leg, each with its own raw data
        runs = [(res[leg], out / leg) for leg in ("self_calibration", "rotation_alignment",
                                                 "noise_floor") if leg in res]
    for one, where in runs:
        assert one["imu"]["crc_errors"] == 0 and one["imu"]["lost_samples"] == 0
        assert (where / "raw" / "imu.bin").stat().st_size >= 36 * one["imu"]["samples"]
    return res


def test_calibration_19pos_through_the_wire(tmp_path):
    res = _run(tmp_path, "calibration-19pos", "sim.scenario=realistic")
    agree = res["agreement"]
    # each difference against its own 1-sigma (the 8 ug bias bound fails on more than
    # 5 % of runs from the bias instability alone, notes of issue 16); Table 7's scale
    # factor and misalignment bounds hold
    assert agree["within_3_sigma"] is True, agree["difference_over_sigma"]
    for group in ("gyro_scale_factor_ppm", "gyro_misalignment_arcsec"):
        assert max(abs(v) for v in agree["difference"][group].values()) \
            <= res["agreement_bounds"][group]
    assert res["truth"]["basis"]["calibration"] == "constant"
    truth = res["truth"]["calibration"]["gyro_scale_factor_ppm"]
    cal = res["calibration"]["gyro_scale_factor_ppm"]
    assert max(abs(cal[k] - truth[k]) for k in truth) < 3.0


def test_compare_and_both_nav_trials_through_the_wire(tmp_path):
    # compare's legs are `bench run nav-trial` runs, one per alignment, each through the
    # wire with its own raw data: this is also the nav-trial test of both alignments
    res = _run(tmp_path, "compare", f"nav.duration_s={CYCLE_S:g}",
               "procedure.compare.noise_floor=true")
    for leg in ("self_calibration", "rotation_alignment", "noise_floor"):
        assert res[leg]["status"] == "completed" and (tmp_path / "compare" / leg).is_dir()
        assert res[leg]["procedure"] == "nav-trial"
    sc = res["self_calibration"]["navigation"]
    assert sc["start_s"] == 615.0 and sc["duration_s"] == CYCLE_S
    assert sc["against_truth"] is True
    v = sc["max_abs_velocity_error_mps"]
    assert v["north"] < 1e-3 and v["east"] < 1e-3, v
    # the baseline's east error: the gyro x scale factor's tilt ramp (test_compare.py)
    ra = res["rotation_alignment"]["navigation"]
    assert ra["start_s"] == 600.0
    ramp = 9.80 * 80e-6 * 3.141592653589793 * 2 * (CYCLE_S / 16)
    assert 0.5 * ramp < ra["max_abs_velocity_error_mps"]["east"] < 2.0 * ramp
    assert res["improvement"]["north"] > 0.9 and res["improvement"]["east"] > 0.9
    floor = res["noise_floor"]["navigation"]["max_abs_velocity_error_mps"]
    assert floor["north"] < 1e-4 and floor["east"] < 1e-4, floor
    report = (tmp_path / "compare" / "report.md").read_text()
    assert "at the noise floor" in report

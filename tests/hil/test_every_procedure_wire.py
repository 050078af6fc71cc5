"""Every procedure end to end through the wire (`bench run <procedure> --sim`: kvh1750 on
a pty, scpi-table on loopback TCP), the way CI and a lab rehearse them. The navigation
trials are shortened to one 16-position cycle; each result is checked against the
physics it must show on the noise-free paper scenario, not only for completing.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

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
    p = subprocess.run(args, capture_output=True, text=True, timeout=200)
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


def test_nav_trial_through_the_wire(tmp_path):
    res = _run(tmp_path, "nav-trial", f"nav.duration_s={CYCLE_S:g}")
    nav = res["navigation"]
    assert nav["start_s"] == 615.0 and nav["duration_s"] == CYCLE_S
    assert nav["against_truth"] is True
    # self-calibrated, noise-free: the largest velocity error of a whole cycle stays
    # at the level of the 3.3 h trial's (0.2 mm/s), far below the uncalibrated ~0.1 m/s
    v = nav["max_abs_velocity_error_mps"]
    assert v["north"] < 1e-3 and v["east"] < 1e-3, v


def test_rotation_alignment_nav_trial_through_the_wire(tmp_path):
    res = _run(tmp_path, "nav-trial", f"nav.duration_s={CYCLE_S:g}",
               "procedure.nav-trial.alignment=rotation-alignment")
    nav = res["navigation"]
    assert nav["start_s"] == 600.0
    # the uncalibrated dKgx (80 ppm) tilts the platform once per cycle: the east error
    # ramps (tests/test_compare.py's hand formula, 9.8 dKgx pi 2 T)
    ramp = 9.80 * 80e-6 * 3.141592653589793 * 2 * (CYCLE_S / 16)
    assert 0.5 * ramp < nav["max_abs_velocity_error_mps"]["east"] < 2.0 * ramp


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


def test_compare_through_the_wire(tmp_path):
    res = _run(tmp_path, "compare", f"nav.duration_s={CYCLE_S:g}",
               "procedure.compare.noise_floor=true")
    for leg in ("self_calibration", "rotation_alignment", "noise_floor"):
        assert res[leg]["status"] == "completed" and (tmp_path / "compare" / leg).is_dir()
    assert res["improvement"]["north"] > 0.9 and res["improvement"]["east"] > 0.9
    # noise-free: the truth leg is at least as good as the self-calibrated one
    floor = res["noise_floor"]["navigation"]["max_abs_velocity_error_mps"]
    assert floor["north"] < 1e-4 and floor["east"] < 1e-4, floor
    report = (tmp_path / "compare" / "report.md").read_text()
    assert "at the noise floor" in report

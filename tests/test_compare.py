"""compare: both alignments on the same simulated sensor, the same navigation trial.

The physics reference is the rotation-modulation tilt of an uncompensated gyro
scale-factor error. A 180 deg outer turn about x_b (about north) leaves an attitude error
phi_n = dK_gx * pi (the turn's signed angle times the scale-factor error), and the error
equation dVe/dt = -g phi_n (f^n = (0, g, 0), conventions.md) turns it into an east
velocity ramp until the next outer turn of the opposite spatial sense takes it back: two
dwell + turn periods later in the 16-position sequence (steps 2 and 4). Over that time
(180 s << the 84 min Schuler period) the ramp reaches g * dK_gx * pi * 2 * period. The
rotation-only baseline does not estimate dK_gx and shows it; self-calibration
compensates dK_gx to < 1 ppm, so its east error must be far below it.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import types

import pytest

from bench.errors import EXIT_ABORTED, EXIT_FAULT, EXIT_OK, EXIT_USAGE, ConfigError
from procedures import compare


def _leg(north: float, east: float) -> dict:
    return {"navigation": {"max_abs_velocity_error_mps": {"north": north, "east": east}}}


def test_improvement_is_the_fractional_reduction_of_the_largest_errors():
    imp = compare.improvement(_leg(0.004, 0.006), _leg(0.87, 0.8))
    assert imp["north"] == pytest.approx(1 - 0.004 / 0.87)   # paper Table 6: 99.5 %
    assert imp["east"] == pytest.approx(1 - 0.006 / 0.8)     # 99.3 %
    assert compare.improvement(_leg(0.1, 0.1), _leg(0.0, 0.2))["north"] is None


def test_leg_options_and_exit_code_precedence():
    args = types.SimpleNamespace(sim=True, config="lab.toml", seed=3, speed=None,
                                 set=["nav.duration_s=100", "sim.scenario=disturbed"])
    assert compare.leg_args(args) == ["--sim", "--config", "lab.toml", "--seed", "3",
                                      "--set", "nav.duration_s=100",
                                      "--set", "sim.scenario=disturbed"]
    assert compare._merged_code({"a": EXIT_OK, "b": EXIT_FAULT}) == EXIT_FAULT
    assert compare._merged_code({"a": EXIT_ABORTED, "b": EXIT_USAGE}) == EXIT_USAGE
    assert compare._merged_code({"a": EXIT_OK, "b": EXIT_OK}) == EXIT_OK
    with pytest.raises(ConfigError, match="two nav-trial legs"):
        compare.make_chain({})




def test_compare_refuses_real_hardware_before_anything_starts(tmp_path):
    args = types.SimpleNamespace(sim=False, config="lab.toml", seed=None, speed=None, set=[])
    with pytest.raises(ConfigError, match="expected --sim"):
        compare.run({"nav": {"duration_s": 100.0}}, tmp_path, args)
    assert not any(tmp_path.iterdir())
    p = subprocess.run([sys.executable, "-m", "procedures.compare", str(tmp_path / "x")],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == EXIT_USAGE and "expected --sim" in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and not (tmp_path / "x").exists()


def test_progress_line_reads_each_legs_own_line():
    line = compare.progress_line({
        "self_calibration": "nav-trial: navigation       1234.0/12495.0 s   10%  ETA 30 s  1σ x 1",
        "rotation_alignment": "nav-trial: alignment     12.0/12480.0 s    0%  ETA -"})
    assert line == "compare: self calibration 10% ETA 30 s | rotation alignment 0%"


@pytest.mark.slow
def test_paper_scenario_compare_end_to_end_says_how_far_each_leg_is(tmp_path, capsys):
    from procedures import modulation

    duration_s = 16 * (modulation.DEFAULT_DWELL_S + modulation.DEFAULT_TURN_S)  # one cycle
    res = compare.run_compare(tmp_path, ["--sim", "--set", "sim.transport=direct", "--set",
                                         f"nav.duration_s={duration_s:g}"],
                              progress=True, every_s=0.5)
    assert res["exit_code"] == 0 and res["status"] == "completed"
    lines = [x for x in capsys.readouterr().out.splitlines() if x.startswith("compare: ")]
    assert lines, "no progress line"
    assert all("self calibration" in x and "rotation alignment" in x
               for x in lines if x.count("|") == 1)
    pct = [int(w[:-1]) for x in lines for w in x.split() if w.endswith("%")]
    assert pct and all(0 <= p <= 100 for p in pct)
    # the last line says where each leg ended, however fast the legs ran
    assert lines[-1].split("|")[0].split()[3] == "100%", lines[-1]
    assert lines[-1].split("|")[1].split()[2] == "100%", lines[-1]

    res = json.loads((tmp_path / "result.json").read_text())
    assert res["procedure"] == "compare" and res["status"] == "completed"
    sc, ra = res["self_calibration"], res["rotation_alignment"]
    for leg in (sc, ra):
        assert leg["status"] == "completed" and leg["navigation"]["duration_s"] == duration_s
    assert (tmp_path / "self_calibration" / "result.json").exists()
    assert (tmp_path / "report.md").read_text().count("Table 8") == 1
    assert (tmp_path / "velocity_error.png").stat().st_size > 5000
    # the baseline's east error: the dK_gx tilt ramp (module docstring)
    dk_gx = sc["truth"]["calibration"]["gyro_scale_factor_ppm"]["x"] * 1e-6  # same sensor
    assert dk_gx == pytest.approx(80e-6)  # paper Table 2
    period = modulation.DEFAULT_DWELL_S + modulation.DEFAULT_TURN_S
    ramp = 9.80 * dk_gx * math.pi * 2 * period
    east_ra = ra["navigation"]["max_abs_velocity_error_mps"]["east"]
    east_sc = sc["navigation"]["max_abs_velocity_error_mps"]["east"]
    assert 0.5 * ramp < east_ra < 2.0 * ramp, (east_ra, ramp)
    assert east_sc < 0.02 * ramp, (east_sc, ramp)
    imp = res["improvement"]
    assert imp["east"] == pytest.approx(1 - east_sc / east_ra)
    assert imp["north"] >= 0.9 and imp["east"] >= 0.9

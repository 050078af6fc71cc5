"""Rules the schema and the path-file reader hold before a run writes anything: the
IMU protocol's rates, fault drills only on the wire, path errors counted as the file
counts its steps (from 1), and no path of zero moves or zero duration."""

from __future__ import annotations

import sys

import _forked
import pytest
from _cli import one_line_error

from bench import pathfile
from bench.errors import ConfigError, PathLimitError
from bench.path import Path, Step
from bench.settings import load_config
from bench.table_limits import path_limits
from drivers.imu.rates import rate_problem
from drivers.table.base import Axis
from procedures import spin_check


def bench(*args: str):
    return _forked.run([sys.executable, "-m", "bench", *args], capture_output=True,
                       text=True, timeout=120)


# -- imu.rate_hz against imu.protocol ----------------------------------------------
def test_kvh1750_rate_outside_its_choices_is_a_config_error_naming_the_key():
    with pytest.raises(ConfigError, match=r"imu\.rate_hz = 400: expected one of 100, 200, "
                                          r"250, 500, 1000 for imu\.protocol 'kvh1750'"):
        load_config(sets=["imu.rate_hz=400"])
    for rate in (100, 200, 250, 500, 1000):
        assert load_config(sets=[f"imu.rate_hz={rate}"]).settings.imu.rate_hz == rate


def test_other_protocols_take_any_rate_in_range_whatever_the_order_of_the_sets():
    for sets in (["imu.protocol=stim300", "imu.rate_hz=400"],
                 ["imu.rate_hz=400", "imu.protocol=can-imu"]):
        assert load_config(sets=sets).settings.imu.rate_hz == 400


def test_drivers_and_schema_share_one_rate_table():
    assert rate_problem("kvh1750", 400) == "expected one of 100, 200, 250, 500, 1000"
    assert rate_problem("kvh1750", 200.5) is not None
    assert rate_problem("stim300", 400) is None
    assert rate_problem("can-imu", 1001) == "expected 100 to 1000"


def test_run_with_a_bad_kvh1750_rate_exits_2_before_writing(tmp_path):
    out = tmp_path / "run"
    p = bench("run", "spin-check", "--sim", "-q", "--out", str(out), "--set",
              "imu.rate_hz=400")
    one_line_error(p, "imu.rate_hz", "250, 500")
    assert not out.exists()


# -- fault drills need the wire ----------------------------------------------------
@pytest.mark.parametrize("sets", [
    ["sim.transport=direct", "sim.faults.imu_nan_rate=0.1"],
    ["sim.faults.imu_nan_rate=0.1", "sim.transport=direct"],
])
def test_direct_transport_refuses_an_armed_fault_drill(sets):
    with pytest.raises(ConfigError, match=r"sim\.faults\.imu_nan_rate = 0\.1: .*direct "
                                          r"transport has no fault injection.*sim\.transport"):
        load_config(sets=sets)


def test_fault_drills_on_the_wire_and_drill_parameters_alone_are_fine():
    load_config(sets=["sim.faults.imu_nan_rate=0.1"])  # wire, the default
    load_config(sets=["sim.transport=direct", "sim.faults.imu_silence_s=2",
                      "sim.faults.interlock_trip_axis=2"])  # no drill armed
    with pytest.raises(ConfigError, match="interlock_trip_at_s"):
        load_config(sets=["sim.transport=direct", "sim.faults.interlock_trip_at_s=0"])


def test_run_with_a_drill_on_the_direct_transport_exits_2_before_writing(tmp_path):
    out = tmp_path / "run"
    p = bench("run", "spin-check", "--sim", "-q", "--out", str(out), "--set",
              "sim.transport=direct", "--set", "sim.faults.imu_nan_rate=0.1")
    one_line_error(p, "sim.faults.imu_nan_rate", "sim.transport")
    assert not out.exists()


# -- path errors count steps from 1 ------------------------------------------------
def test_generated_path_errors_count_moves_from_1():
    path = Path("p", 20.0, [Step(1.0, Axis.INNER, "move_by", 10.0, 10.0, 10.0),
                            Step(5.0, Axis.OUTER, "move_by", 10.0, 40.0, 10.0)])
    limits = path_limits(load_config())
    with pytest.raises(PathLimitError, match=r"^path 'p' step 2 \(t=5 s, axis 2\): rate 40"):
        path.check(limits)


def test_run_path_from_a_file_names_the_file_and_its_step(tmp_path):
    f = tmp_path / "travel.toml"
    f.write_text('format_version = 1\nname = "z"\nsteps = [ { dwell_s = 1 }, { axis = '
                 '"outer", move_by = 720.0, rate_deg_s = 30.0, accel_deg_s2 = 30.0 } ]\n')
    cfg = load_config(sets=[f"procedure.spin-check.path_file={f}",
                            "table.outer_travel_deg=[-100, 100]"])
    with pytest.raises(PathLimitError, match=rf"^path file {f} step 2 \(t=1 s, axis 2\): "
                                             "target 720 deg is beyond the travel"):
        spin_check.build_path(cfg).check(path_limits(cfg))


def test_run_beyond_travel_names_step_1_not_step_0(tmp_path):
    p = bench("run", "spin-check", "--sim", "-q", "--out", str(tmp_path / "run"), "--set",
              "table.inner_travel_deg=[-10,10]")
    err = one_line_error(p, "step 1 (t=1 s, axis 1)", "beyond the travel")
    assert "step 0" not in err


# -- no zero moves, no zero-length path --------------------------------------------
@pytest.mark.parametrize("steps, words", [
    ([{"axis": "inner", "move_by": 0.0, "rate_deg_s": 10.0, "accel_deg_s2": 10.0}],
     "step 1: move_by = 0 turns the inner axis by 0 deg, expected a move of non-zero"),
    ([{"axis": "outer", "move_by": 90.0, "rate_deg_s": 10.0, "accel_deg_s2": 10.0},
      {"axis": "outer", "move_to": 90.0, "rate_deg_s": 10.0, "accel_deg_s2": 10.0}],
     "step 2: move_to = 90 turns the outer axis by 0 deg"),
    ([{"dwell_s": 0}], "the steps end at 0 s, expected a path of positive duration"),
])
def test_zero_move_or_zero_duration_is_refused(steps, words):
    with pytest.raises(ConfigError, match=words):
        pathfile.from_dict({"format_version": 1, "name": "z", "steps": steps})


def test_path_check_of_a_zero_move_exits_2_naming_the_step(tmp_path):
    f = tmp_path / "zeromove.toml"
    f.write_text('format_version = 1\nname = "z"\nsteps = [ { axis = "inner", move_by = '
                 '0.0, rate_deg_s = 10.0, accel_deg_s2 = 10.0 } ]\n')
    p = bench("path", "check", str(f))
    one_line_error(p, f"path file {f} step 1", "non-zero degrees")

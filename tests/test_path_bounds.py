"""The bench's own bounds on a path (bench.table_limits): a path file, any path the
runner is given and a hand move of ``bench table`` stay finite and commandable (exit 2,
one line, nothing moves); bench path check's observability costs bounded memory and
time whatever the duration; bench path design checks its files before it searches."""

from __future__ import annotations

import json
import re
import sys

import _forked
import numpy as np
import pytest

from bench import pathfile
from bench.cli import main
from bench.errors import ConfigError, PathLimitError
from bench.nav import observability as obs
from bench.path import Path, Step
from bench.settings import load_config
from drivers.table.base import Axis, AxisLimits

LIMITS = {axis: AxisLimits() for axis in Axis}  # 30 deg/s, 30 deg/s^2, no stops


def _move(**change) -> dict:
    return {"axis": "inner", "move_by": 90.0, "rate_deg_s": 3.0, "accel_deg_s2": 30.0,
            **change}


def _doc(*steps: dict, **top) -> dict:
    return {"format_version": 1, "name": "t", "steps": list(steps), **top}


def _write(tmp_path, *steps: dict) -> str:
    f = tmp_path / "p.toml"
    f.write_text('format_version = 1\nname = "t"\nsteps = [\n' + "".join(
        "  { " + ", ".join(f"{k} = {json.dumps(v)}" for k, v in st.items()) + " },\n"
        for st in steps) + "]\n")
    return str(f)


@pytest.mark.parametrize("steps, top, message", [
    ([_move(move_by=1e300)], {}, "step 1: move_by = 1e+300, expected -2e+09 to 2e+09 deg"),
    ([{"axis": "outer", "move_to": -3e9, "rate_deg_s": 3.0, "accel_deg_s2": 3.0}], {},
     "step 1: move_to = -3e+09, expected -2e+09 to 2e+09 deg"),
    ([_move(rate_deg_s=1e-300)], {},
     "step 1: rate_deg_s = 1e-300, expected 0.001 to 1000 deg/s (the least"),
    ([_move(rate_deg_s=1e200)], {}, "step 1: rate_deg_s = 1e+200, expected 0.001 to 1000"),
    ([{"dwell_s": 1.0}, _move(accel_deg_s2=1e-9)], {},
     "step 2: accel_deg_s2 = 1e-09, expected 0.001 to 1000 deg/s^2"),
    ([{"dwell_s": 1e308}], {}, "step 1: the dwell of 1e+308 s ends at 1e+308 s, "
                               "expected the path to end within 2e+06 s"),
    ([{"dwell_s": 1.5e6}, {"dwell_s": 1e6}], {},
     "step 2: the dwell of 1e+06 s ends at 2.5e+06 s"),
    ([_move(move_by=1e8)], {},
     "step 1: the move of 1e+08 deg at 3 deg/s ends at 33333333.4333 s, expected the path"),
    ([_move()], {"duration_s": 2000000.5},  # the digits that tell it from the bound
     "duration_s = 2000000.5, expected 0 to 2e+06 s"),
    ([{"dwell_s": 2000000.001}], {}, "the dwell of 2000000.001 s ends at 2000000.001 s"),
    ([_move(at_s=1e300)], {}, "step 1: the move of 90 deg at 3 deg/s ends at 1e+300 s"),
    ([_move()], {"duration_s": 3e6}, "duration_s = 3e+06, expected 0 to 2e+06 s"),
])
def test_a_path_file_beyond_the_bounds_names_the_step_and_the_range(steps, top, message):
    with pytest.raises(ConfigError, match=re.escape(f"path file p.toml {message}"
                                                    if "step" in message else message)):
        pathfile.from_dict(_doc(*steps, **top), "path file p.toml")


def test_the_bounds_themselves_are_accepted():
    # 1 deg at 0.001 deg/s and 0.001 deg/s^2: 1000 s + 1 s of ramps; the path ends at 2e6 s
    pf = pathfile.from_dict(_doc(_move(rate_deg_s=0.001, accel_deg_s2=0.001, move_by=1.0),
                                 {"dwell_s": 2e6 - 1001.0}))
    pf.check(LIMITS)
    assert pf.path.duration_s == 2e6


@pytest.mark.parametrize("step, words", [
    (_move(move_by=1e300), ["step 1", "move_by = 1e+300", "2e+09 deg"]),
    ({"dwell_s": 1e308}, ["step 1", "dwell", "within 2e+06 s"]),
    (_move(rate_deg_s=1e-300), ["step 1", "rate_deg_s = 1e-300", "0.001 to 1000 deg/s"]),
])
def test_path_check_of_a_huge_or_tiny_step_is_one_line_exit_2(tmp_path, capsys, step,
                                                               words):
    f = _write(tmp_path, step)
    assert main(["path", "check", f]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err and f in err
    for w in words:
        assert w in err


@pytest.mark.parametrize("path, message", [
    (Path("p", 3e6, []), r"path 'p': duration 3e\+06 s, expected \(0, 2e\+06\] s"),
    (Path("p", 1e4, [Step(0.0, Axis.INNER, "move_by", 90.0, 1e-4, 3.0)]),
     r"step 1 .*: rate 0.0001 deg/s is below the least .*; expected \[0.001, 30\] deg/s"),
    (Path("p", 1e4, [Step(0.0, Axis.OUTER, "move_by", 90.0, 3.0, 1e-300)]),
     r"acceleration 1e-300 deg/s\^2 is below .*expected \[0.001, 30\] deg/s\^2"),
    (Path("p", 1e4, [Step(0.0, Axis.INNER, "move_by", 1e300, 3.0, 3.0)]),
     r"step 1 .*: 1e\+300 deg at 3 deg/s ends at 3.33333e\+299 s, expected a move that "
     r"ends within 2e\+06 s"),
    (Path("p", 1e4, [Step(0.0, Axis.INNER, "move_by", float("nan"), 3.0, 3.0)]),
     "move_by nan deg at 0 s, expected finite numbers"),
])
def test_any_path_the_runner_is_given_is_bounded(path, message):
    with pytest.raises(PathLimitError, match=message):
        path.check(LIMITS)


def test_the_longest_nav_trial_passes_and_a_longer_one_is_refused(tmp_path):
    """2e6 s: an alignment path of up to 1e6 s, then nav.duration_s's cap of 1e6 s."""
    from bench.table_limits import path_limits
    from procedures import nav_trial

    cfg = load_config(None, ["nav.duration_s=1e6"], sim=True)
    path = nav_trial.build_path(cfg)
    path.check(path_limits(cfg))
    f = _write(tmp_path, {"dwell_s": 1.5e6})
    cfg = load_config(None, ["nav.duration_s=1e6", "procedure.nav-trial.alignment="
                             "rotation-alignment",
                             f"procedure.rotation-alignment.path_file={f}"], sim=True)
    with pytest.raises(PathLimitError, match=r"path 'nav-trial' step \d+ .*expected a move "
                                             r"that ends within 2e\+06 s"):
        nav_trial.build_path(cfg).check(path_limits(cfg))


def test_a_run_of_a_huge_move_is_exit_2_before_anything_opens(tmp_path):
    f = _write(tmp_path, _move(move_by=1e300))
    out = tmp_path / "run"
    p = _forked.run([sys.executable, "-m", "bench", "run", "spin-check", "--sim", "--out",
                     str(out), "--set", f"procedure.spin-check.path_file={f}"],
                    capture_output=True, text=True, timeout=60)
    assert p.returncode == 2, p.stderr
    assert "Traceback" not in p.stderr and "Warning" not in p.stderr
    assert "step 1: move_by = 1e+300" in p.stderr
    assert json.loads((out / "result.json").read_text())["status"] == "failed"
    assert not (out / "raw").exists()


@pytest.mark.slow  # two checks of an 11.6-day path: 5 s
def test_observability_costs_bounded_points_whatever_the_duration(tmp_path, capsys):
    assert obs.segment_count(1440.0, 1.0) == 1440  # the built-in paths: 1 s segments
    assert obs.segment_count(1e6, 1.0) == obs.MAX_SEGMENTS
    path = Path("p", 1e6, [Step(10.0, Axis.INNER, "move_by", 90.0, 10.0, 10.0)])
    c_rn, _, _ = obs.segment_kinematics(path, 1.0, 39.9, (0.0, 0.0, 0.0))
    assert c_rn.shape == (obs.MAX_SEGMENTS, 3, 3)
    f = _write(tmp_path, {"dwell_s": 1e6})
    assert main(["path", "check", f, "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["observability_segments"] == obs.MAX_SEGMENTS
    assert np.isfinite(list(rep["observability"].values())).all()
    assert main(["path", "check", f]) == 0
    assert f"in {obs.MAX_SEGMENTS} segments of 244.1 s" in capsys.readouterr().out


PORT = ["--port", "socket://127.0.0.1:9"]


@pytest.mark.parametrize("args, words", [
    (["move", "inner", "1e300", *PORT], ["axis 1 to 1e+300 deg", "beyond +-6e+07 deg"]),
    (["moveby", "outer", *PORT, "--", "-1e300"], ["axis 2 by -1e+300 deg", "+-6e+07 deg"]),
    (["moveby", "inner", "1e9", *PORT, "--set", "table.max_rate_deg_s=10"],
     ["axis 1 by 1e+09 deg", "+-2e+07 deg", "rate limit 10 deg/s"]),
    (["rate", "inner", "1e-300", *PORT], ["rate 1e-300 deg/s", "0.001 deg/s"]),
])
def test_table_demand_beyond_the_bounds_is_exit_2_nothing_sent(capsys, args, words):
    # port 9 is never opened: a check after opening it would be exit 4, connection refused
    assert main(["table", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "nothing sent" in err
    for w in words:
        assert w in err


@pytest.fixture
def no_search(monkeypatch):
    from procedures import path_design

    def search(*args, **kwargs):
        raise AssertionError("the search started")
    monkeypatch.setattr(path_design, "search", search)


def test_design_refuses_an_existing_path_file_before_the_search(tmp_path, capsys,
                                                                no_search):
    out = tmp_path / "mine.toml"
    out.write_text("edited by hand\n")
    assert main(["path", "design", "--budget-s", "615", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "the file exists (it is not overwritten" in err
    assert out.read_text() == "edited by hand\n"


@pytest.mark.parametrize("report, words", [
    ("missing/r.md", ["--report", "does not exist"]),
    (".", ["--report", "is a directory"]),
    ("d.toml", ["--report", "the same file as --out"]),
])
def test_design_checks_the_report_before_the_search(tmp_path, capsys, no_search, report,
                                                    words):
    out = tmp_path / "d.toml"
    assert main(["path", "design", "--budget-s", "615", "--out", str(out),
                 "--report", str(tmp_path / report)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    for w in words:
        assert w in err
    assert not out.exists()


def test_design_default_report_is_beside_the_path_file(tmp_path):
    from procedures.path_design import default_report_file

    assert default_report_file(tmp_path / "v1.2" / "d") == tmp_path / "v1.2" / "d.md"
    assert default_report_file("d.toml").name == "d.md"


def test_design_never_writes_its_report_over_a_config_or_a_path_file(tmp_path, capsys,
                                                                      no_search):
    cfg = tmp_path / "lab.toml"
    cfg.write_text("[table]\nmax_rate_deg_s = 20\n")
    mine = tmp_path / "mine.toml"
    mine.write_text("edited by hand\n")
    out = str(tmp_path / "d.toml")
    for args, words in (
            (["--report", str(cfg), "--config", str(cfg)], "is the --config file"),
            (["--report", str(mine)], "an existing .toml file")):
        assert main(["path", "design", "--budget-s", "615", "--out", out, *args]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and words in err, err
    assert cfg.read_text() == "[table]\nmax_rate_deg_s = 20\n"
    assert mine.read_text() == "edited by hand\n"


def test_a_plot_never_writes_over_the_path_file_it_draws(tmp_path, capsys):
    assert main(["path", "export", "spin-check", "--out", str(tmp_path / "p.toml")]) == 0
    odd = tmp_path / "p.png"  # a path file named as an image
    odd.write_bytes((tmp_path / "p.toml").read_bytes())
    capsys.readouterr()
    for args in ([str(odd)], [str(odd), "--out", str(odd)]):
        assert main(["path", "plot", *args]) == 2
        err = capsys.readouterr().err.strip()
        assert "is the path file being plotted" in err and len(err.splitlines()) == 1, err
    assert odd.read_bytes() == (tmp_path / "p.toml").read_bytes()

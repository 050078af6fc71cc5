"""Path files (docs/path-files.md): format, built-in files, path_file, bench path check,
and the covariance-only bound against the chain run on simulated data."""

from __future__ import annotations

import json

import numpy as np
import pytest

from bench import pathfile
from bench.cli import main
from bench.errors import ConfigError
from bench.nav.attitude import gimbal_dcm
from bench.nav.covariance import kinematics
from bench.path import Path, Step
from bench.settings import load_config, resolve
from bench.simulate import resolved_cfg, run_path
from drivers.table.base import Axis
from procedures import (
    calibration_19pos,
    modulation,
    nav_trial,
    rotation_alignment,
    self_calibration,
    spin_check,
)
from procedures.path_bound import predict
from procedures.paths import BUILTINS, file_name, generate


@pytest.mark.parametrize("name", list(BUILTINS))
def test_shipped_file_is_the_generator_exactly(name):
    shipped = pathfile.builtin(file_name(name)).path
    made = generate(name, load_config())
    assert shipped.steps == made.steps
    assert shipped.phases == made.phases
    assert shipped.duration_s == made.duration_s


@pytest.mark.parametrize("module", [self_calibration, rotation_alignment, spin_check])
def test_procedures_run_the_shipped_file_and_the_generator_when_changed(module):
    cfg = load_config()
    assert module.build_path(cfg).steps == module.generate_path(cfg).steps


def test_changed_setting_uses_the_generator_and_excludes_path_file(tmp_path):
    cfg = load_config(sets=["procedure.self-calibration.calibration_s=360"])
    assert self_calibration.build_path(cfg).duration_s == 625.0
    f = tmp_path / "p.toml"
    pathfile.write(self_calibration.build_path(load_config()), f)
    cfg["procedure"]["self-calibration"]["path_file"] = str(f)
    cfg = resolve(cfg, sim=False)  # a changed dict is settings once resolved
    with pytest.raises(ConfigError, match=r"path_file is set.*calibration_s"):
        self_calibration.build_path(cfg)


def test_round_trip_and_sequential_dwells(tmp_path):
    path = Path("t", 40.0, [Step(1.25, Axis.INNER, "move_by", 90.0, 10.0, 20.0),
                            Step(37.0 / 3.0, Axis.OUTER, "move_to", -45.0, 7.0, 3.0)],
                [(0.0, 20.0, "calibration"), (20.0, 40.0, "fine-alignment")])
    back = pathfile.from_dict(__import__("tomllib").loads(pathfile.dumps(path)))
    assert back.path.steps == path.steps and back.path.phases == path.phases
    doc = {"format_version": 1, "name": "seq", "steps": [
        {"dwell_s": 2.0}, {"axis": "inner", "move_by": 90.0, "rate_deg_s": 10.0,
                           "accel_deg_s2": 10.0},
        {"dwell_s": 3.0}, {"axis": "outer", "move_to": 30.0, "rate_deg_s": 10.0,
                           "accel_deg_s2": 10.0}, {"dwell_s": 1.0}]}
    pf = pathfile.from_dict(doc)
    # 90 deg at 10 deg/s, 10 deg/s^2: 9 + 1 = 10 s; 30 deg: 3 + 1 = 4 s
    assert [s.at_s for s in pf.path.steps] == [2.0, 15.0]
    assert pf.path.duration_s == 20.0 and pf.move_steps == [2, 4]


@pytest.mark.parametrize("change, message", [
    ({"format_version": 2}, "format_version = 2, expected 1"),
    ({"colour": 1}, r"unknown key\(s\) \['colour'\]"),
    ({"steps": [{"axis": "inner", "move_by": 1.0, "rate_deg_s": 1.0}]},
     "step 1: missing accel_deg_s2"),
    ({"steps": [{"dwell_s": 1.0}, {"axis": "middle", "move_by": 1.0, "rate_deg_s": 1.0,
                                   "accel_deg_s2": 1.0}]}, "step 2: axis = 'middle'"),
    ({"steps": [{"axis": 1, "move_by": 1.0, "move_to": 2.0, "rate_deg_s": 1.0,
                 "accel_deg_s2": 1.0}]}, "step 1: expected exactly one of move_by"),
    ({"steps": [{"dwell_s": 5.0}, {"at_s": 1.0, "axis": 1, "move_by": 1.0,
                                   "rate_deg_s": 1.0, "accel_deg_s2": 1.0}]},
     "step 2: at_s = 1 is before the previous step ends at 5 s"),
])
def test_format_errors_name_the_step(change, message):
    doc = {"format_version": 1, "name": "x",
           "steps": [{"axis": "inner", "move_by": 1.0, "rate_deg_s": 1.0,
                      "accel_deg_s2": 1.0}], **change}
    with pytest.raises(ConfigError, match=message):
        pathfile.from_dict(doc)


def test_check_beyond_rate_limit_is_exit_2_naming_the_step(tmp_path, capsys):
    text = pathfile.builtin("self-calibration.toml").path
    f = tmp_path / "fast.toml"
    pathfile.write(text, f)
    lines = f.read_text().splitlines()
    k = next(i for i, ln in enumerate(lines) if "at_s = 53.4" in ln)  # the 3rd move
    lines[k] = lines[k].replace("rate_deg_s = 25.0", "rate_deg_s = 45.0")
    f.write_text("\n".join(lines) + "\n")
    assert main(["path", "check", str(f)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "step 3 (t=53.4 s, axis 2): rate 45 deg/s is beyond the table limit" in err[0]
    assert main(["path", "check", str(f), "--set", "table.max_rate_deg_s=50"]) == 0


def test_check_json_has_duration_and_observability(tmp_path, capsys):
    f = tmp_path / "sc.toml"
    assert main(["path", "export", "self-calibration", "--out", str(f)]) == 0
    capsys.readouterr()
    assert main(["path", "check", str(f), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["duration_s"] == 615.0 and rep["bound"] is None
    assert set(rep["observability"]) >= {"Vx", "dKgx", "dKgzx"}


def test_nav_trial_repeats_the_cycle_file(tmp_path):
    cfg = load_config(sets=["nav.duration_s=3000"])
    s = nav_trial.settings(cfg)
    align = self_calibration.build_path(cfg)
    old = modulation.modulation_path(s["scheme"], duration_s=3000.0, start_s=615.0)
    assert nav_trial.build_path(cfg).steps == list(align.steps) + old.steps
    cycle = tmp_path / "cycle.toml"
    cycle.write_text('format_version = 1\nname = "two"\nsteps = [\n'
                     '  { dwell_s = 20.0 },\n'
                     '  { axis = "inner", move_by = 180.0, rate_deg_s = 20.0, '
                     'accel_deg_s2 = 20.0 },\n  { dwell_s = 20.0 },\n'
                     '  { axis = "inner", move_by = -180.0, rate_deg_s = 20.0, '
                     'accel_deg_s2 = 20.0 },\n]\n')
    cfg["procedure"]["nav-trial"]["path_file"] = str(cycle)
    cfg = resolve(cfg, sim=False)  # a changed dict is settings once resolved
    path = nav_trial.build_path(cfg)
    mod = path.steps[len(align.steps):]
    # cycle: 20 + 10 + 20 + 10 = 60 s; 3000 s hold 50 cycles of two moves
    assert len(mod) == 100 and mod[0].at_s == 635.0 and mod[2].at_s == 695.0
    assert {m.value_deg for m in mod} == {180.0, -180.0}


def test_calibration_19pos_phases_by_name(tmp_path):
    cfg = load_config()
    own = calibration_19pos.generate_path(cfg)
    f = tmp_path / "c19.toml"
    pathfile.write(Path(own.name, own.duration_s, own.steps, own.phases[:1]), f)
    cfg["procedure"]["calibration-19pos"]["path_file"] = str(f)
    cfg = resolve(cfg, sim=False)  # a changed dict is settings once resolved
    with pytest.raises(ConfigError, match="needs phases named 'setup' and"):
        calibration_19pos.build_path(cfg)


def test_self_calibration_file_needs_a_calibration_phase(tmp_path):
    cfg = load_config()
    path = self_calibration.build_path(cfg)
    f = tmp_path / "nophase.toml"
    pathfile.write(Path(path.name, path.duration_s, path.steps, []), f)
    cfg["procedure"]["self-calibration"]["path_file"] = str(f)
    cfg = resolve(cfg, sim=False)  # a changed dict is settings once resolved
    with pytest.raises(ConfigError, match="no phase named 'calibration'"):
        self_calibration.build_path(cfg)


def test_kinematics_matches_gimbal_dcm():
    a, b = np.array([10.0, 100.0, -37.0]), np.array([-80.0, 5.0, 200.0])
    c, _, dv = kinematics(a, b, np.zeros(3), np.zeros(3), 100.0, 0.7, 0.0, (0.0, 0.0, 0.0))
    for k in range(3):
        np.testing.assert_allclose(c[k], gimbal_dcm(np.radians(a[k]), np.radians(b[k])),
                                   atol=1e-15)
    # specific force is up, 1 g, whatever the attitude
    np.testing.assert_allclose(np.linalg.norm(dv, axis=1) * 100.0, 9.80, atol=0.02)


def test_covariance_only_bound_is_the_chain_sigma_on_simulated_data():
    """The prediction (ideal motion, no data) against the chain run on the World's
    noisy samples of the same path: a short self-calibration path, scenario realistic."""
    over = {"procedure": {"self-calibration": {
        "calibration_s": 160.0, "fine_alignment_s": 60.0, "coarse_s": 60.0,
        "initial_dwell_s": 5.0, "fine_turns": 2}}}
    cfg = resolved_cfg("realistic", **over)
    path = self_calibration.build_path(cfg)
    batch, _, _ = run_path(cfg, path)
    chain = self_calibration.make_chain(cfg)
    chain.feed(batch)
    res = chain.result()
    pred = predict(path, cfg)
    for g in ("accel_bias_ug", "gyro_scale_factor_ppm", "gyro_misalignment_arcsec"):
        for k, sig in pred["calibration"][g].items():
            assert sig == pytest.approx(res["calibration"]["sigma"][g][k], rel=0.03), (g, k)
    for k, sig in pred["attitude"].items():
        assert sig == pytest.approx(res["alignment"]["sigma"][k], rel=0.03), k
    b = pred["bound"]
    assert b["worst_normalised"] == max(b["normalised"].values())
    assert b["normalised"]["accel_bias_ug.x"] == b["terms"]["accel_bias_ug.x"] / 8.0


@pytest.mark.parametrize("name", ["designed-615-realistic.toml", "designed-450-realistic.toml"])
def test_designed_example_paths_are_valid_self_calibration_paths(name):
    from pathlib import Path as FsPath

    from bench.table_limits import path_limits

    f = FsPath(__file__).resolve().parents[1] / "docs" / "paths" / name
    pf = pathfile.load(f)
    pf.check(path_limits(load_config()))
    phases = {n for _, _, n in pf.path.phases}
    assert {"coarse-alignment", "calibration", "fine-alignment"} <= phases
    inner, outer = pf.path.final_angles_deg()
    assert inner % 360.0 == pytest.approx(0.0, abs=1e-9)
    assert outer % 360.0 == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("make, expected", [
    (lambda p: p.write_bytes(b"\x00\x01TOML?"), "a binary file; expected a TOML text file"),
    (lambda p: p.write_bytes(b"name = '\xff'\n"), "not UTF-8 text (byte 8)"),
    (lambda p: p.mkdir(), "is a directory; expected a TOML file"),
    (lambda p: None, "does not exist"),
    (lambda p: p.write_text("x = \n"), "not valid TOML"),
])
def test_a_path_file_that_is_not_toml_text_is_one_line(tmp_path, capsys, make, expected):
    f = tmp_path / "path.toml"
    make(f)
    assert main(["path", "check", str(f)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith(f"bench: path file {f}"), err
    assert expected in err, err


def test_covariance_check_of_the_longest_path_is_refused_at_once(tmp_path, capsys):
    # a 2e6 s dwell (MAX_PATH_S) passes the path bounds; --covariance runs the filter
    # sample by sample, so beyond path_bound.MAX_SAMPLES it is refused with one line
    # (it exhausted memory before); the SVD observability part still answers
    f = tmp_path / "long.toml"
    f.write_text('format_version = 1\nname = "t"\nsteps = [ { dwell_s = 2e6 } ]\n')
    assert main(["path", "check", str(f), "--json"]) == 0
    capsys.readouterr()
    assert main(["path", "check", str(f), "--covariance"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "2e+07 samples" in err[0] and "100000 s" in err[0]


def test_prediction_in_chunks_is_the_one_array_run(monkeypatch):
    # the ideal increments are made CHUNK_SAMPLES at a time: the figures do not depend
    # on the chunk (a chunk boundary inside each phase, against one chunk)
    from procedures import path_bound
    from procedures.paths import generate

    cfg = load_config()
    path = generate("self-calibration", cfg)
    whole = predict(path, cfg)
    monkeypatch.setattr(path_bound, "CHUNK_SAMPLES", 777)
    assert predict(path, cfg) == whole

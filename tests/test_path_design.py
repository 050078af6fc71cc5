"""bench path design: designs are valid paths, the search keeps the best, the written
file runs through bench path check, and the built-in design is the built-in path."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from bench import pathfile
from bench.cli import main
from bench.errors import ConfigError
from bench.settings import load_config, resolve
from bench.table_limits import path_limits
from procedures import path_design as pd
from procedures import self_calibration as sc
from procedures.path_bound import predict


def _cfg(*sets: str) -> dict:
    return load_config(sets=["sim.scenario=realistic", *sets], sim=True)


def test_builtin_design_is_the_builtin_path():
    cfg = _cfg()
    designed = pd.build(pd.builtin_design(cfg), 615.0)
    builtin = sc.build_path(cfg)
    assert len(designed.steps) == len(builtin.steps)
    for a, b in zip(designed.steps, builtin.steps):
        assert (a.axis, a.value_deg, a.max_rate_deg_s) == (b.axis, b.value_deg,
                                                          b.max_rate_deg_s)
        assert a.at_s == pytest.approx(b.at_s, abs=1e-9)


def test_mutated_designs_are_valid_paths_home_and_at_rest_for_coarse():
    cfg = _cfg("table.max_rate_deg_s=20", "table.max_accel_deg_s2=15")
    limits = path_limits(cfg)
    rng = np.random.default_rng(3)
    d = pd.builtin_design(cfg)
    assert (d.rate_deg_s, d.accel_deg_s2, d.fine_accel_deg_s2) == (20.0, 15.0, 15.0)
    built = 0
    for _ in range(200):
        d2 = pd._mutate(d, rng, 615.0, 20.0, 15.0)
        try:
            path = pd.build(d2, 615.0)
        except ValueError:
            continue
        path.check(limits)   # within the (lowered) table limits
        built += 1
        inner, outer = path.final_angles_deg()
        assert inner % 360.0 == pytest.approx(0.0, abs=1e-9)
        assert outer % 360.0 == pytest.approx(0.0, abs=1e-9)
        coarse = next(b for a, b, n in path.phases if n == "coarse-alignment")
        cal = next(b for a, b, n in path.phases if n == "calibration")
        assert pd.MIN_COARSE_S <= coarse <= pd.MAX_COARSE_S and coarse < cal
        ri, ro = path.rates_deg_s(np.linspace(coarse - 1.0, coarse + 1.0, 41))
        assert not np.any(ri) and not np.any(ro)   # at rest where the coarse window ends
        d = d2
    assert built > 100


def test_coarse_phase_sets_t_s_and_conflicts_with_coarse_s(tmp_path):
    path = pd.build(pd.builtin_design(_cfg()), 615.0)
    f = tmp_path / "d.toml"
    pathfile.write(path, f)
    cfg = _cfg(f"procedure.self-calibration.path_file={f}")
    chain = sc.make_chain(cfg)
    coarse = next(b for a, b, n in path.phases if n == "coarse-alignment")
    assert chain.n_coarse == round(coarse * chain.rate_hz)
    cfg["procedure"]["self-calibration"]["coarse_s"] = 200.0
    cfg = resolve(cfg, sim=False)  # a changed dict is settings once resolved
    with pytest.raises(ConfigError, match="set one of them"):
        sc.make_chain(cfg)


def test_budget_too_small_is_exit_2(tmp_path, capsys):
    assert main(["path", "design", "--budget-s", "100", "--out",
                 str(tmp_path / "x.toml")]) == 2
    assert "--budget-s 100" in capsys.readouterr().err


@pytest.mark.slow
def test_design_beats_its_seed_and_writes_a_checked_file(tmp_path, capsys):
    """A short search (8 candidates, 450 s): the result is no worse than the built-in
    turn list in the same budget, passes bench path check, and its predicted bound at
    full resolution is the one the report and the JSON give."""
    out = tmp_path / "d450.toml"
    assert main(["path", "design", "--budget-s", "450", "--scenario", "realistic",
                 "--out", str(out), "--evaluations", "8", "--seed", "2"]) == 0
    wrote = capsys.readouterr().out.strip().splitlines()[-1]
    assert re.search(r"against the built-in [\d.]+ .*: \d+\.\d % (lower|higher)$", wrote), wrote
    assert main(["path", "check", str(out), "--json", "--covariance", "--scenario",
                 "realistic"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["duration_s"] == 450.0
    cfg = _cfg()
    seed = pd.builtin_design(cfg)
    seed.cal_s = min(seed.cal_s, 450.0 - pd.MIN_FINE_S)
    seed_bound = predict(pd.build(seed, 450.0), cfg)["bound"]["worst_normalised"]
    assert rep["bound"]["worst_normalised"] <= seed_bound * 1.002
    assert f"{rep['bound']['worst_normalised']:.4f}" in (tmp_path / "d450.md").read_text()

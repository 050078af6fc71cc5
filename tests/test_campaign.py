"""Campaigns: the spec and its cases, refusal before anything runs, the table's columns."""

from __future__ import annotations

import math

import pytest

from bench.campaign.spec import parse_spec, validate
from bench.campaign.table import case_row, flatten_result, write_table
from bench.cli import main
from bench.errors import ConfigError

SPIN = 'procedure = "spin-check"\nseeds = { first = 3, count = 2 }\n'


def test_grid_times_seeds_gives_every_case_once_with_the_direct_default() -> None:
    spec = parse_spec({"procedure": "spin-check", "seeds": {"first": 5, "count": 3},
                       "set": {"sim.scenario": "realistic"},
                       "grid": {"site.latitude_deg": [0.0, 30.0],
                                "procedure.spin-check.turn_deg": [90.0, 45.0]}})
    cases = spec.cases()
    assert len(cases) == 2 * 2 * 3
    assert len({c.case_id for c in cases}) == len(cases)
    assert cases[0].case_id == "latitude_deg-0_turn_deg-90_seed-0005"
    assert {c.seed for c in cases} == {5, 6, 7}
    assert all(c.overrides["sim.transport"] == "direct" for c in cases)
    assert {(c.overrides["site.latitude_deg"], c.overrides["procedure.spin-check.turn_deg"])
            for c in cases} == {(0.0, 90.0), (0.0, 45.0), (30.0, 90.0), (30.0, 45.0)}
    assert "site.latitude_deg=30.0" in cases[-1].sets()


def test_distinct_seeds_give_each_grid_point_its_own_and_the_grid_is_sampled_first() -> None:
    from bench.campaign.engine import run_order

    spec = parse_spec({"procedure": "spin-check", "seeds": {"first": 10, "count": 2,
                                                              "distinct": True},
                       "grid": {"site.latitude_deg": [0.0, 30.0, 60.0]}})
    cases = spec.cases()
    assert [c.seed for c in cases] == [10, 11, 12, 13, 14, 15]
    assert cases[2].case_id == "latitude_deg-30_seed-0012"
    order = run_order(cases)
    assert {c.overrides["site.latitude_deg"] for c in order[:3]} == {0.0, 30.0, 60.0}
    assert sorted(c.seed for c in order[:3]) == [10, 12, 14]


@pytest.mark.parametrize("text, words", [
    (SPIN + '[grid]\n"site.latitude_deg" = [10.0, 95.0]\n',
     ["case latitude_deg-95_seed-0003", "site.latitude_deg", "out of range"]),
    (SPIN + '[set]\n"sim.scenaro" = "lab"\n', ["case seed-0003", "sim.scenaro", "scenario"]),
    (SPIN + '[set]\n"sim.faults.imu_silence_at_s" = 4.0\n',
     ["case seed-0003", "sim.faults.imu_silence_at_s", "wire"]),
    (SPIN + '[grid]\n"procedure.spin-check.rate_deg_s" = [30.0, 900.0]\n',
     ["case rate_deg_s-900_seed-0003"]),
    (SPIN + 'seed = 3\n', ["unknown key 'seed'"]),
    ('procedure = "self-calib"\n', ["key procedure", "self-calibration"]),
    (SPIN + '[grid]\n"site.latitude_deg" = 10.0\n', ["[grid]", "list"]),
    ('procedure = "spin-check"\nseeds = { first = 1, count = 2, distinct = 1 }\n',
     ["key seeds.distinct", "true or false"]),
    ('worker_memory_mb = "2 GB"\n' + SPIN, ["key worker_memory_mb", "integer >= 1", "MB"]),
    ('procedure = "spin-check"\nseeds = { first = 1, count = 100000000 }\n',
     ["100000000 cases", "at most 100000", "split the campaign"]),
    ('procedure = "spin-check"\nseeds = { first = 1, count = 1000 }\n'
     '[grid]\n"sim.scenario" = ["paper", "lab"]\n"site.latitude_deg" = '
     + str([float(k) for k in range(60)]) + '\n', ["120000 cases", "at most 100000"]),
])
def test_a_bad_spec_is_refused_before_anything_runs(tmp_path, capsys, text, words) -> None:
    spec = tmp_path / "bad.toml"
    spec.write_text(text)
    out = tmp_path / "campaign"
    assert main(["campaign", "run", str(spec), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    for w in words:
        assert w in err
    assert not out.exists()  # no directory, no cluster, no case


def test_validate_names_the_first_bad_case_and_its_key() -> None:
    spec = parse_spec({"procedure": "self-calibration", "seeds": {"first": 1, "count": 1},
                       "grid": {"sim.attitude.pitch_deg": [0.5, 120.0]}}, "spec.toml")
    with pytest.raises(ConfigError, match=r"spec.toml: case pitch_deg-120_seed-0001: "
                                          r"config key sim.attitude.pitch_deg"):
        validate(spec)


RESULT = {
    "procedure": "self-calibration", "status": "completed", "reason": None,
    "imu": {"rate_hz": 200, "samples": 123000},
    "calibration": {"gyro_scale_factor_ppm": {"x": 81.5, "y": -95.0, "z": -120.0},
                    "sigma": {"gyro_scale_factor_ppm": {"x": 0.5, "y": 0.4, "z": 0.4}}},
    "alignment": {"heading_deg": 359.99, "pitch_deg": 0.5, "coarse_heading_deg": 0.3,
                  "sigma": {"heading_arcsec": 36.0, "pitch_arcsec": 0.5}},
    "truth": {"calibration": {"gyro_scale_factor_ppm": {"x": 80.0, "y": -95.0, "z": -120.0}},
              "alignment": {"heading_deg": 0.01, "pitch_deg": 0.5}},
    "history": [1, 2, 3],
}


def test_flattened_figures_fold_estimate_truth_residual_and_sigma() -> None:
    flat = flatten_result(RESULT)
    key = "calibration.gyro_scale_factor_ppm.x"
    assert flat[f"{key}.estimate"] == 81.5 and flat[f"{key}.truth"] == 80.0
    assert flat[f"{key}.residual"] == pytest.approx(1.5) and flat[f"{key}.sigma"] == 0.5
    # heading across north: 359.99 against 0.01 is -0.02 deg, sigma in degrees
    assert flat["alignment.heading_deg.residual"] == pytest.approx(-0.02)
    assert flat["alignment.heading_deg.sigma"] == pytest.approx(0.01)
    assert flat["alignment.coarse_heading_deg"] == 0.3
    assert flat["imu.samples"] == 123000
    assert not any(k.startswith(("truth.calibration", "history", "status")) for k in flat)


def test_a_compare_result_flattens_each_leg_under_its_name() -> None:
    merged = {"procedure": "compare", "status": "completed",
              "self_calibration": {**RESULT, "procedure": "nav-trial"},
              "improvement": {"north": 0.6, "east": 0.85}}
    flat = flatten_result(merged)
    assert flat["self_calibration.calibration.gyro_scale_factor_ppm.x.residual"] == \
        pytest.approx(1.5)
    assert flat["improvement.east"] == 0.85


def test_the_parquet_schema_has_the_case_columns_first_then_typed_figures(tmp_path) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    ok = {"case_id": "a", "seed": 1, "overrides": {"site.latitude_deg": 30.0},
          "wall_s": 8.5, "exit_code": 0}
    bad = {**ok, "case_id": "b", "seed": 2, "exit_code": 4}
    rows = [case_row(ok, RESULT),
            case_row(bad, {"procedure": "self-calibration", "status": "failed",
                           "reason": "IMU silent"})]
    write_table(tmp_path / "cases.parquet", rows, ["site.latitude_deg"])
    t = pq.read_table(tmp_path / "cases.parquet")
    assert t.schema.names[:7] == ["case_id", "seed", "site.latitude_deg", "status",
                                  "reason", "wall_s", "exit_code"]
    assert t.schema.field("seed").type == pa.int64()
    assert t.schema.field("reason").type == pa.string()
    col = t.column("calibration.gyro_scale_factor_ppm.x.residual").to_pylist()
    assert col[0] == pytest.approx(1.5) and col[1] is None
    assert t.column("reason").to_pylist() == [None, "IMU silent"]
    assert math.isclose(t.column("wall_s").to_pylist()[0], 8.5)


def test_the_chi_square_interval_of_an_rms_over_sigma_ratio() -> None:
    from bench.campaign.stats import chi2_interval

    # chi2(10): 2.5 % point 3.247, 97.5 % point 20.483 (tables)
    lo, hi = chi2_interval(1.0, 10)
    assert lo == pytest.approx(math.sqrt(10 / 20.483), rel=1e-3)
    assert hi == pytest.approx(math.sqrt(10 / 3.247), rel=1e-3)


def test_the_report_finds_an_honest_filter_honest_and_the_improvement_band(tmp_path) -> None:
    import json

    import numpy as np

    from bench.campaign.report import write_campaign_report

    rng = np.random.default_rng(7)
    rows = []
    for seed in range(1, 401):
        sigma = 0.5 + rng.random()  # per-case 1-sigma; errors drawn from it
        est = 80.0 + sigma * rng.standard_normal()
        leg = {"procedure": "nav-trial", "status": "completed",
               "calibration": {"gyro_scale_factor_ppm": {"x": est},
                               "sigma": {"gyro_scale_factor_ppm": {"x": sigma}}},
               "truth": {"calibration": {"gyro_scale_factor_ppm": {"x": 80.0}}}}
        res = {"procedure": "compare", "status": "completed", "self_calibration": leg,
               "improvement": {"north": seed / 400.0, "east": 0.9}}
        rows.append(case_row({"case_id": f"s{seed}", "seed": seed, "overrides": {},
                              "wall_s": 1.0, "exit_code": 0}, res))
    write_table(tmp_path / "cases.parquet", rows, [])
    write_campaign_report(tmp_path)
    rep = json.loads((tmp_path / "report.json").read_text())
    st = rep["terms"]["self_calibration.calibration.gyro_scale_factor_ppm.x"]
    assert st["n"] == 400
    # RMS / mean sigma of errors drawn at each case's sigma: sqrt(E s^2) / E s = 1.04
    assert 0.95 < st["rms_over_sigma"] < 1.15
    assert st["interval_95"][0] < st["rms_over_sigma"] < st["interval_95"][1]
    north = rep["compare"]["improvement_north"]
    assert north["median"] == pytest.approx(0.50, abs=0.01)
    assert north["p5"] == pytest.approx(0.05, abs=0.01)
    assert north["fraction_at_least_0.5"] == pytest.approx(201 / 400)
    assert rep["compare"]["improvement_east"]["fraction_at_least_0.8"] == 1.0
    assert (tmp_path / "report.md").read_text().count("![") >= 1


def test_against_the_nominal_an_rms_that_grows_with_its_sigma_is_physics(tmp_path) -> None:
    """A grid over latitude whose heading errors grow as 1/cos(latitude), with the filter's
    sigma growing alike: the largest RMS is far over the nominal one, and the report shows
    that the sigma grew by as much (RMS/sigma there about 1)."""
    import json

    import numpy as np

    from bench.campaign.report import write_campaign_report

    rng = np.random.default_rng(3)

    def rows(lats: list[float], seeds: int) -> list[dict]:
        out = []
        for lat in lats:
            for seed in range(seeds):
                sigma = 40.0 / 3600.0 * math.cos(math.radians(40.0)) / math.cos(
                    math.radians(lat))
                res = {"procedure": "self-calibration", "status": "completed",
                       "alignment": {"heading_deg": sigma * rng.standard_normal(),
                                     "sigma": {"heading_arcsec": sigma * 3600.0}},
                       "truth": {"alignment": {"heading_deg": 0.0}}}
                out.append(case_row({"case_id": f"{lat}-{seed}", "seed": seed,
                                     "overrides": {"site.latitude_deg": lat},
                                     "wall_s": 1.0, "exit_code": 0}, res))
        return out

    nominal, grid = tmp_path / "nominal", tmp_path / "grid"
    nominal.mkdir()
    grid.mkdir()
    write_table(nominal / "cases.parquet", rows([40.0], 400), ["site.latitude_deg"])
    write_table(grid / "cases.parquet", rows([0.0, 40.0, 70.0], 300), ["site.latitude_deg"])
    write_campaign_report(grid, nominal)
    worst = json.loads((grid / "report.json").read_text())["against_nominal"][
        "alignment.heading_deg"]
    assert worst["at"] == "site.latitude_deg = 70.0"
    grows = math.cos(math.radians(40.0)) / math.cos(math.radians(70.0))  # 2.24
    assert worst["ratio"] == pytest.approx(grows, rel=0.15)
    assert worst["sigma_ratio"] == pytest.approx(grows, rel=1e-9)
    assert worst["interval_95"][0] < 1.0 < worst["interval_95"][1]
    assert "| site.latitude_deg = 70.0 (n 300) | " in (grid / "report.md").read_text()
    pooled = math.sqrt(sum((math.cos(math.radians(40.0)) / math.cos(math.radians(lat))) ** 2
                           for lat in (0.0, 40.0, 70.0)) / 3)  # 1.48
    assert worst["grid_rms_over_nominal"] == pytest.approx(pooled, rel=0.1)
    # the largest of 3 RMS/sigma values over 300 honest cases: under 1.087 95 % of the time
    assert worst["chance_95_largest"] == pytest.approx(1.087, abs=0.002)


def test_the_largest_of_k_ratios_by_chance() -> None:
    from scipy.stats import chi2

    from bench.campaign.stats import largest_ratio_95

    assert largest_ratio_95(1, 100) == pytest.approx(math.sqrt(chi2.ppf(0.95, 100) / 100))
    assert largest_ratio_95(36, 8) == pytest.approx(1.776, abs=1e-3)
    assert largest_ratio_95(36, 8) > largest_ratio_95(8, 8) > largest_ratio_95(8, 36)


@pytest.mark.parametrize("address, words", [
    ("garbage", ["--scheduler garbage", "missing port"]),
    ("tcp://10.0.0.5", ["missing port"]),
    ("tcp://10.0.0.5:99999", ["1 to 65535"]),
    ("foo://10.0.0.5:8786", ["unknown protocol 'foo'"]),
])
def test_a_scheduler_address_that_cannot_be_one_is_refused_first(tmp_path, capsys, address,
                                                                  words) -> None:
    spec = tmp_path / "spec.toml"
    spec.write_text(SPIN)
    out = tmp_path / "campaign"
    for args in (["campaign", "run", str(spec)], ["campaign", "replay", str(tmp_path)]):
        assert main([*args, "--out", str(out), "--scheduler", address]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "tcp://10.0.0.5:8786" in err
        for w in words:
            assert w in err
        assert not out.exists()

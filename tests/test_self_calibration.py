"""The 615 s self-calibration chain on the simulated world against its truth.

Targets are the paper's (method.md): Table 4 calibration residuals and Table 5
alignment errors, for the noise-free ``paper`` scenario. Truth comes from the World:
the true errors of its settings and the true C_r^n at the last sample.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from bench.errors import FilterDiverged
from bench.nav.attitude import euler_difference_arcsec
from bench.simulate import resolved_cfg, run_path
from drivers.imu.base import ImuBatch
from procedures import paper
from procedures import self_calibration as sc

TABLE5_LIMITS_ARCSEC = np.array(list(paper.TABLE5_ARCSEC.values()))  # heading, pitch, roll


def _run(cfg: dict, batches: int | None = None):
    batch, world, c_rn = run_path(cfg, sc.build_path(cfg))
    chain = sc.make_chain(cfg)
    if batches is None:
        chain.feed(batch)
    else:
        rng = np.random.default_rng(batches)
        cuts = np.sort(rng.choice(np.arange(1, len(batch)), batches, replace=False))
        for a, b in zip(np.r_[0, cuts], np.r_[cuts, len(batch)]):
            chain.feed(ImuBatch(batch.index[a:b], batch.dtheta_rad[a:b], batch.dv_mps[a:b],
                                batch.status[a:b], batch.counter[a:b],
                                batch.temperature_c[a:b], batch.rate_hz))
    return chain, chain.result(), world, c_rn


def _residuals(res: dict, world) -> dict[str, float]:
    truth = world.settings.errors.to_dict()
    return {g: max(abs(res["calibration"][g][k] - truth[g][k]) for k in truth[g])
            for g in paper.TABLE4}


@pytest.fixture(scope="module")
def paper_run():
    return _run(resolved_cfg("paper"))


def test_paper_calibration_beats_table4(paper_run):
    chain, res, world, _ = paper_run
    worst = _residuals(res, world)
    for group, limit in paper.TABLE4.items():
        assert worst[group] <= limit, (group, worst[group])
    # the extra states are estimated too (accel scale factor alias into the bias)
    truth = world.settings.errors
    est = chain.errors(chain.calibration_est)
    assert np.max(np.abs(est.accel_scale_factor_ppm - truth.accel_scale_factor_ppm)) < 1.0
    assert np.max(np.abs(est.gyro_drift_deg_h - truth.gyro_drift_deg_h)) < 2e-3


def test_paper_alignment_beats_table5(paper_run):
    chain, res, world, c_rn = paper_run
    err = np.abs(euler_difference_arcsec(chain.c_rn(), c_rn[-1]))
    assert np.all(err <= TABLE5_LIMITS_ARCSEC), err
    # the path ends at gimbal (0, 0): the reported attitude is the base's
    a = res["alignment"]
    assert abs(a["heading_deg"] - 1.0) * 3600 <= 0.5
    assert abs(a["pitch_deg"] - 0.5) * 3600 <= 0.7
    assert abs(a["roll_deg"] - 0.2) * 3600 <= 0.25
    assert abs(a["coarse_heading_deg"] - 1.0) < 1.0
    assert set(res["compensation"]) >= {"gyro_scale_factor_ppm", "accel_bias_ug"}


def test_result_independent_of_batching_and_deterministic(paper_run):
    _, res, _, _ = paper_run
    _, res2, _, _ = _run(resolved_cfg("paper"), batches=97)
    assert res2 == res  # bit for bit: same floats in every group


def test_history_and_live(paper_run):
    chain, _, _, _ = paper_run
    h = chain.history()
    assert h["t_s"].size >= 615
    sig = h["groups"]["gyro_scale_factor_ppm"]["sigmas"]
    assert sig[-1, 0] < sig[0, 0] / 100  # the filter learned the scale factors
    live = chain.live()
    assert live["phase"] == "fine-alignment"
    assert live["time_s"] == pytest.approx(615.0)


@pytest.mark.slow
@pytest.mark.parametrize("heading_deg,lat_deg", [(137.0, 39.9), (251.0, 0.0), (359.0, 60.0)])
def test_robust_heading_latitude(heading_deg, lat_deg):
    cfg = resolved_cfg("paper", site={"latitude_deg": lat_deg},
                       sim={"attitude": {"heading_deg": heading_deg}})
    chain, res, world, c_rn = _run(cfg)
    dh = (res["alignment"]["coarse_heading_deg"] - heading_deg + 180.0) % 360.0 - 180.0
    assert abs(dh) < 1.0
    err = np.abs(euler_difference_arcsec(chain.c_rn(), c_rn[-1]))
    assert np.all(err <= 2 * TABLE5_LIMITS_ARCSEC), err
    worst = _residuals(res, world)
    for group, limit in paper.TABLE4.items():
        assert worst[group] <= 2 * limit, (group, worst[group])


def test_garbage_data_is_a_divergence():
    cfg = resolved_cfg("paper")
    batch, _, _ = run_path(cfg, sc.build_path(cfg))
    dv = batch.dv_mps.copy()
    dv[400 * 200:, 0] += 0.5 / 200  # a 0.5 m/s^2 accelerometer step: no model explains it
    chain = sc.make_chain(cfg)
    with pytest.raises(FilterDiverged, match="diverged"):
        chain.feed(ImuBatch(batch.index, batch.dtheta_rad, dv, batch.status, batch.counter,
                            batch.temperature_c, batch.rate_hz))


def test_too_little_data_is_reported():
    cfg = resolved_cfg("paper")
    chain = sc.make_chain(cfg)
    n = 2000
    chain.feed(ImuBatch(np.arange(n), np.zeros((n, 3)), np.zeros((n, 3)),
                        np.zeros(n, np.uint8), np.arange(n), np.zeros(n)))
    with pytest.raises(Exception, match="coarse alignment needs"):
        chain.result()


def test_module_interface():
    assert sc.NAME == "self-calibration"
    # its [procedure.self-calibration] model: every key with help, a default in range
    assert set(sc.SETTINGS.model_fields) >= {"calibration_s", "coarse_s", "path_file"}
    for key, info in sc.SETTINGS.model_fields.items():
        assert info.description, key
    sc.SETTINGS.model_validate(sc.SETTINGS().model_dump())
    path = sc.build_path({})
    assert path.duration_s == pytest.approx(615.0)
    assert math.isclose(sum(1 for p in path.phases if p[2] == "calibration"), 1)


@pytest.mark.slow
def test_lab_scenario_long_stored_sensor_is_recovered_within_table7_bounds():
    """Scenario ``lab``: gyro errors aged to method.md's three-year sizes (scale factors
    up to 300 ppm, misalignments up to 60") on the disturbed base. Self-calibration must
    bring them back within the lab's Table 7 agreement bounds (3 ppm, 5"). (The
    accelerometer biases are Table 2's plus the 5 ug bias instability, as in
    ``disturbed``: their check against the instantaneous truth is in the Monte Carlo.)"""
    cfg = resolved_cfg("lab")
    assert cfg["nav"]["duration_s"] == 5040.0  # the lab's 1.4 h navigation
    chain, res, world, c_rn = _run(cfg)
    truth = world.settings.errors
    assert np.max(np.abs(truth.gyro_scale_factor_ppm)) == 300.0
    worst = _residuals(res, world)
    assert worst["gyro_scale_factor_ppm"] <= 3.0, worst
    assert worst["gyro_misalignment_arcsec"] <= 5.0, worst


@pytest.mark.slow
def test_result_truth_is_at_the_instant_the_bias_estimates_refer_to(tmp_path):
    """result.json's truth for the accel bias and the gyro drift is the constant plus the
    world's bias-instability state at the end of the calibration (what refers_to says the
    estimates are of), the fine alignment's at the end of the data (615 s); the other
    terms the constant. The state is checked against bench/simulate's own snapshot of a
    World of the same seed."""
    from bench.session import run_session

    code, res = run_session("self-calibration", tmp_path / "run", sim=True, quiet=True,
                            seed=5, sets=["sim.scenario=realistic", "sim.transport=direct"])
    assert code == 0
    cfg = resolved_cfg("realistic", sim={"seed": 5})
    _, world, _ = run_path(cfg, sc.build_path(cfg), snap_s=(350.0, 615.0))
    const = world.settings.errors.to_dict()
    for group, t_s in (("calibration", 350.0), ("alignment", 615.0)):
        drift_gm, bias_gm = world.bias_snapshots[t_s]
        truth, refers = res["truth"][group], res[group]["refers_to"]
        basis = res["truth"]["basis"][group]
        for key, part in (("accel_bias_ug", bias_gm), ("gyro_drift_deg_h", drift_gm)):
            assert refers[key] == basis[key] == f"constant + bias instability at {t_s:g} s"
            expect = np.array(list(const[key].values())) + part
            np.testing.assert_allclose(list(truth[key].values()), expect, rtol=1e-12)
        assert np.max(np.abs(bias_gm)) > 0.5  # the state is not negligible on this seed
    basis = res["truth"]["basis"]["calibration"]
    assert basis["gyro_scale_factor_ppm"] == "constant"
    assert res["truth"]["calibration"]["gyro_scale_factor_ppm"] == const["gyro_scale_factor_ppm"]
    assert res["truth"]["basis"]["alignment"]["heading_deg"] == "constant"

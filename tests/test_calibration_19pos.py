"""calibration-19pos: its path realises the sensor-frame turns, its filter finds the
simulated sensor's errors, and it agrees with self-calibration (paper Table 7).

References: the rotation each gimbal move makes in the sensor frame, computed from
C_r^b = R_x(outer) R_y(inner) (conventions.md) and compared with the named +-90 deg turn
about the sensor axis; the World's true error parameters; the Table 7 bounds.
"""

from __future__ import annotations

import math
import pathlib
from dataclasses import replace

import numpy as np
import pytest

try:
    import tomllib
except ImportError:  # Python 3.10
    import tomli as tomllib

from bench.nav.attitude import DEG, dcm_from_euler, gimbal_dcm, rotvec_to_dcm
from bench.nav.zupt_filter import ZuptNoise
from bench.path import Path
from bench.simulate import resolved_cfg, run_path
from drivers.table.base import Axis
from procedures import calibration_19pos as c19

AXES = {"X": np.array([1.0, 0.0, 0.0]), "Y": np.array([0.0, 1.0, 0.0]),
        "Z": np.array([0.0, 0.0, 1.0])}


def test_path_turns_the_sensor_about_its_own_axes_in_the_19_position_order():
    inner, outer = c19.START_GIMBAL_DEG
    labels = []
    for label, axis, d in c19.gimbal_turns():
        before = gimbal_dcm(inner * DEG, outer * DEG)
        if axis is Axis.INNER:
            inner += d
        else:
            outer += d
        after = gimbal_dcm(inner * DEG, outer * DEG)
        rel = before.T @ after  # the turn expressed in the sensor frame before it
        name = "Y+" if label == "transfer Y" and d > 0 else \
            "Y-" if label == "transfer Y" else label
        sign = 1.0 if name[1] == "+" else -1.0
        expect = rotvec_to_dcm(AXES[name[0]] * sign * 90.0 * DEG)
        assert np.allclose(rel, expect, atol=1e-12), (label, d)
        if label != "transfer Y":
            labels.append(label)
    assert tuple(labels) == c19.SEQUENCE and len(labels) == 18
    # start attitude (1, -91, -91) deg on a level base: x down, y west, z north
    c_rn = dcm_from_euler(1.0 * DEG, 0.0, 0.0) @ gimbal_dcm(*(np.array(
        c19.START_GIMBAL_DEG) * DEG))
    north_up_east = {"x": c_rn[:, 0], "y": c_rn[:, 1], "z": c_rn[:, 2]}
    assert north_up_east["x"][1] < -0.999 and north_up_east["y"][2] < -0.999 \
        and north_up_east["z"][0] > 0.999
    # timing: 70 s dwells around the first turn, 20 s around the others, 9 s turns
    path = c19.build_path({"procedure": {c19.NAME: {"compare_with": "none"}}})
    setup_s = path.phases[0][1]
    assert path.duration_s == pytest.approx(setup_s + 2 * 70 + 19 * 2 * 20 + 20 * 9)


def _worst(res: dict, truth: dict, groups: tuple[str, ...]) -> dict[str, float]:
    cal = res["calibration"]
    return {g: max(abs(cal[g][k] - truth[g][k]) for k in truth[g]) for g in groups}


@pytest.mark.parametrize("lag_s", [0.0, 0.4])
def test_noise_free_19_position_filter_finds_every_error_term(lag_s):
    """lag_s: every move starts that much after its plan, as on the wire (command
    latency); the filter must not take a late move for a dwell."""
    cfg = resolved_cfg("paper", procedure={c19.NAME: {"compare_with": "none"}})
    path = c19.build_path(cfg)
    lagged = Path(path.name, path.duration_s, [replace(s, at_s=s.at_s + lag_s)
                                               for s in path.steps], path.phases)
    batch, world, _ = run_path(cfg, lagged)
    chain = c19.make_chain(cfg)
    for part in np.array_split(np.arange(len(batch)), 7):  # batching must not matter
        chain.feed(_take(batch, part))
    res = chain.result()
    truth = world.settings.errors.to_dict()
    worst = _worst(res, truth, tuple(truth))
    # noise-free: well inside the paper's Table 4 residuals (0.749 ug, 0.118 ppm, 0.213")
    assert worst["accel_bias_ug"] < 0.2
    assert worst["gyro_scale_factor_ppm"] < 0.05
    assert worst["gyro_misalignment_arcsec"] < 0.05
    assert worst["gyro_drift_deg_h"] < 1e-3
    assert worst["accel_scale_factor_ppm"] < 0.5
    assert worst["accel_misalignment_arcsec"] < 0.5
    assert "self_calibration" not in res


def _take(batch, idx):
    from drivers.imu.base import ImuBatch

    return ImuBatch(batch.index[idx], batch.dtheta_rad[idx], batch.dv_mps[idx],
                    batch.status[idx], batch.counter[idx], batch.temperature_c[idx],
                    batch.rate_hz)


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["realistic", "disturbed", "lab"])
def test_sensor_agrees_with_self_calibration_like_with_like(scenario):
    """Same simulated sensor (noise and 5 ug / 0.003 deg/h bias instability), the 19-position
    path then the 615 s self-calibration path, as `bench run calibration-19pos`. Each
    difference is judged against its own 1-sigma (both calibrations as estimates of the
    constant errors); the Table 7 bounds hold for the scale factors and misalignments.
    The 8 ug bound on the accelerometer bias is not asserted per run: the bias
    instability alone makes it fail on more than 5 % of runs (notes: the bound).
    On the swaying base (disturbed, lab) a static gyrocompass over the first dwell reads
    the sway rate as Earth rate and the filter ends 215 ppm off; the i0 coarse alignment
    does not."""
    cfg = resolved_cfg(scenario, sim={"seed": 1})
    batch, world, _ = run_path(cfg, c19.build_path(cfg))
    chain = c19.make_chain(cfg)
    chain.feed(batch)
    res = chain.result()
    agree = res["agreement"]
    diff, sig, z = agree["difference"], agree["sigma"], agree["difference_over_sigma"]
    assert res["calibration"]["refers_to"]["accel_bias_ug"] == "constant"
    assert res["self_calibration"]["calibration"]["refers_to"]["accel_bias_ug"] \
        .startswith("constant + bias instability at 350")
    for group in c19.AGREEMENT:
        assert len(diff[group]) == len(res["calibration"][group])
        for c, d in diff[group].items():
            ref_s = res["calibration"]["sigma"][group][c]
            sc_s = res["self_calibration"]["calibration"]["sigma"][group][c]
            assert sig[group][c] >= math.hypot(ref_s, sc_s) - 1e-12
            assert z[group][c] == pytest.approx(d / sig[group][c])
            assert abs(z[group][c]) < 3.0, (group, c, d, sig[group][c])
    for group in ("gyro_scale_factor_ppm", "gyro_misalignment_arcsec"):
        assert max(abs(v) for v in diff[group].values()) <= c19.AGREEMENT[group]
    assert agree["within_3_sigma"] is True
    # the accelerometer bias difference of independent estimates of the constant carries
    # the instability of the self-calibration's estimate (it follows the bias at 350 s)
    assert sig["accel_bias_ug"]["x"] > 5.0
    # each calibration is right on its own: scale factors and misalignments within 4
    # sigma of the truth
    truth = world.settings.errors.to_dict()
    for res_k in (res, res["self_calibration"]):
        cal = res_k["calibration"]
        for g in ("gyro_scale_factor_ppm", "gyro_misalignment_arcsec"):
            for k in truth[g]:
                assert abs(cal[g][k] - truth[g][k]) < 4.0 * cal["sigma"][g][k] + 0.1, (g, k)


SENSOR2 = pathlib.Path(__file__).resolve().parents[1] / "campaigns" / \
    "calibration_19pos_sensor2_config.toml"


def sensor2_cfg(seed: int, **procedure: object) -> dict:
    """The second sensor and site (another latitude, heading and error set) over
    `realistic`, as `bench run --config campaigns/calibration_19pos_sensor2_config.toml`."""
    with open(SENSOR2, "rb") as f:
        extra = tomllib.load(f)
    return resolved_cfg(extra["sim"]["scenario"], site=extra["site"],
                        sim={"seed": seed, "attitude": extra["sim"]["attitude"],
                             "imu_errors": extra["sim"]["imu_errors"]},
                        procedure={c19.NAME: {"compare_with": "none", **procedure}})


def _sim_noise(cfg: dict) -> ZuptNoise:
    """The simulator's noise as a truth model. Its base is motionless and the direct
    transport does not quantise: the velocity a dwell measures is the navigation error
    alone (zero-velocity noise 0)."""
    n = cfg["sim"]["noise"]
    return ZuptNoise(n["gyro_arw_deg_rt_h"], n["accel_white_ug_rt_hz"], 0.0,
                     n["gyro_bias_instability_deg_h"], n["accel_bias_instability_ug"],
                     n["bias_tau_s"])


@pytest.mark.slow
def test_reference_sigma_is_its_true_error_against_the_constant_under_the_sensor_noise():
    """Truth-model covariance analysis (the filter's gains and transitions applied to a
    truth model with the simulator's noise: white noise, and the 5 ug / 0.003 deg/h,
    tau 300 s Gauss-Markov instability on top of constant errors) along one run on the
    second sensor. The reference's printed 1-sigma equals the true 1-sigma of its error
    against the constant truth. The same filter with the instability as a random walk
    on the constants (the former model) prints 2.6 ug on the accelerometer bias x while
    its error against the constant is 5 ug: it estimates the bias at the end. The base
    is motionless, so a zero-velocity noise of a lab bench's 2 mm/s would print
    scale-factor and misalignment sigmas 4-7 % above their true errors."""
    cfg = sensor2_cfg(1)
    path = c19.build_path(cfg)
    batch, _, _ = run_path(cfg, path)
    truth = _sim_noise(cfg)
    ratio = {}
    for model in ("shipped", "random-walk", "bench 2 mm/s"):
        if model == "bench 2 mm/s":
            cfg = sensor2_cfg(1, zero_velocity_sigma_mps=0.002)
        chain = c19.make_chain(cfg)
        f = chain.filter
        kw = {"model": model} if model == "random-walk" else {}
        chain.filter = c19.Filter19(cfg, chain.path, f.t0_s, f.cal_end_s, f.rate_hz,
                                    truth=truth, **kw)
        chain.feed(batch)
        printed = chain.result()["calibration"]["sigma"]
        true_const, _ = chain.filter.true_sigma()
        ratio[model] = {f"{g}.{k}": true_const.to_dict()[g][k] / printed[g][k]
                        for g in printed for k in printed[g]}
    from bench.nav import _zupt_loop, zupt_filter

    assert zupt_filter.N_TRUTH == _zupt_loop.N_TRUTH
    for term, r in ratio["shipped"].items():
        assert 0.97 < r < 1.03, (term, r)
    assert ratio["random-walk"]["accel_bias_ug.x"] > 1.6
    assert ratio["random-walk"]["accel_bias_ug.y"] > 1.5
    assert max(ratio["bench 2 mm/s"][f"gyro_misalignment_arcsec.{k}"]
               for k in ("xy", "xz", "yx", "yz", "zx", "zy")) < 0.97


@pytest.mark.slow
def test_reference_errors_against_the_constant_truth_match_its_sigma_on_a_second_sensor():
    """Monte Carlo on the second sensor (16 seeds, direct transport): every term's
    error against the constant truth over the printed 1-sigma. A consistent filter
    keeps the RMS over 16 seeds of each term below 1.5 (chi-square, 16 degrees of
    freedom: exceeded with probability 0.003) and every single one below 4."""
    z: dict[str, list[float]] = {}
    for seed in range(1, 17):
        cfg = sensor2_cfg(seed)
        batch, world, _ = run_path(cfg, c19.build_path(cfg))
        chain = c19.make_chain(cfg)
        chain.feed(batch)
        cal = chain.result()["calibration"]
        truth = world.settings.errors.to_dict()
        for g in truth:
            for k in truth[g]:
                z.setdefault(f"{g}.{k}", []).append(
                    (cal[g][k] - truth[g][k]) / cal["sigma"][g][k])
    for term, v in z.items():
        assert math.sqrt(np.mean(np.square(v))) < 1.5, (term, v)
        assert max(abs(x) for x in v) < 4.0, (term, v)

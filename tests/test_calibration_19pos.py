"""calibration-19pos: its path realises the sensor-frame turns, its filter finds the
simulated sensor's errors, and it agrees with self-calibration (paper Table 7).

References: the rotation each gimbal move makes in the sensor frame, computed from
C_r^b = R_x(outer) R_y(inner) (conventions.md) and compared with the named +-90 deg turn
about the sensor axis; the World's true error parameters; the Table 7 bounds.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from bench.nav.attitude import DEG, dcm_from_euler, gimbal_dcm, rotvec_to_dcm
from bench.path import Path
from bench.simulate import resolved_cfg, run_path
from drivers.table.base import Axis
from procedures import calibration_19pos as c19

pytestmark = pytest.mark.slow  # end-to-end procedure runs: the full tier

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

"""The alignment paths: timing of method.md, table limits, end state, settings."""

from __future__ import annotations

import numpy as np
import pytest

from bench.errors import ConfigError, PathLimitError
from drivers.table.base import Axis, AxisLimits
from procedures.alignment_paths import rotation_alignment_path, self_calibration_path

LIMITS = {Axis.INNER: AxisLimits(), Axis.OUTER: AxisLimits()}  # 30 deg/s, 30 deg/s^2


def _sampled(path, rate_hz=100.0):
    t = np.arange(0.0, path.duration_s + 0.5 / rate_hz, 1.0 / rate_hz)
    inner, outer = path.angles_deg(t)
    w_in, w_out = path.rates_deg_s(t)
    return t, inner, outer, w_in, w_out


@pytest.mark.parametrize("build", [self_calibration_path, rotation_alignment_path])
def test_within_default_table_limits_and_ends_at_zero_at_rest(build):
    path = build()
    path.check(LIMITS)
    t, inner, outer, w_in, w_out = _sampled(path)
    # sampled rates and finite-difference accelerations stay inside 30 deg/s, 30 deg/s^2
    assert np.max(np.abs(w_in)) <= 30.0 + 1e-9 and np.max(np.abs(w_out)) <= 30.0 + 1e-9
    acc = np.abs(np.diff(np.stack([w_in, w_out]), axis=1)) / np.diff(t)
    assert acc.max() <= 30.0 + 1e-6
    assert path.final_angles_deg() == pytest.approx((0.0, 0.0), abs=1e-9)
    assert inner[-1] == pytest.approx(0.0, abs=1e-9) and outer[-1] == pytest.approx(0.0, abs=1e-9)
    assert w_in[-1] == 0.0 and w_out[-1] == 0.0


def test_self_calibration_timing_and_phases():
    path = self_calibration_path()
    assert path.duration_s == 615.0
    assert path.phases == [(0.0, 350.0, "calibration"), (350.0, 615.0, "fine-alignment")]
    cal = [s for s in path.steps if s.at_s < 350.0]
    fine = [s for s in path.steps if s.at_s >= 350.0]
    # calibration uses both axes, and every calibration move is over by 350 s
    assert {s.axis for s in cal} == {Axis.INNER, Axis.OUTER}
    assert max(s.at_s + s.duration_s() for s in cal) <= 350.0 + 1e-9
    # fine alignment: azimuth only, alternating direction, each turn followed by the
    # 1.5 s rest that absorbs command latency, so the path ends at rest
    assert all(s.axis == Axis.INNER for s in fine)
    assert [np.sign(s.value_deg) for s in fine] == [1, -1] * (len(fine) // 2)
    ends = [s.at_s + s.duration_s() for s in fine]
    assert fine[0].at_s == 350.0
    assert np.allclose([s.at_s for s in fine[1:]], np.array(ends[:-1]) + 1.5, atol=1e-6)
    assert ends[-1] == pytest.approx(615.0 - 1.5, abs=1e-6)
    t, inner, outer, w_in, w_out = _sampled(path)
    assert np.all(outer[t >= 350.0] == 0.0)
    # during fine alignment the table is at rest only at the reversals
    assert np.mean(np.abs(w_in[t >= 350.0]) > 1.0) > 0.9


def test_self_calibration_turns_every_imu_axis_while_it_is_horizontal():
    """Each r axis must be rotated about while horizontal (scale factor -> tilt)."""
    from bench.nav.attitude import DEG, gimbal_dcm

    path = self_calibration_path()
    t, inner, outer, w_in, w_out = _sampled(path, 20.0)
    cal = t < 350.0
    turned = np.zeros(3)
    for k in np.flatnonzero(cal):
        c_rb = gimbal_dcm(inner[k] * DEG, outer[k] * DEG)
        # angular rate of r relative to b, in r: inner about r's y, outer about b's x
        w_r = np.array([0.0, w_in[k], 0.0]) + c_rb.T @ np.array([w_out[k], 0.0, 0.0])
        up_r = c_rb.T @ np.array([0.0, 1.0, 0.0])   # b's up (static level base) in r
        for i in range(3):
            if abs(up_r[i]) < 0.2:            # axis i is horizontal
                turned[i] += abs(w_r[i]) / 20.0
    assert np.all(turned >= 180.0), turned


def test_rotation_alignment_timing():
    path = rotation_alignment_path()
    assert path.duration_s == 600.0
    assert all(s.axis == Axis.INNER for s in path.steps)
    # the last turn ends 1.5 s before the end: the path ends at rest
    assert path.steps[-1].at_s + path.steps[-1].duration_s() == pytest.approx(598.5, abs=1e-6)
    assert path.phases == [(0.0, 600.0, "fine-alignment")]


def test_settings_from_config_and_bad_keys():
    cfg = {"procedure": {"rotation-alignment": {"turns": 10, "accel_deg_s2": 10},
                         "self-calibration": {"calibration_rate_deg_s": 22}}}
    path = rotation_alignment_path(cfg)
    assert len(path.steps) == 10 and path.steps[0].max_accel_deg_s2 == 10.0
    path = self_calibration_path(cfg)
    assert path.steps[0].max_rate_deg_s == 22.0 and path.duration_s == 615.0
    with pytest.raises(ConfigError, match="procedure.self-calibration.bogus"):
        self_calibration_path({"procedure": {"self-calibration": {"bogus": 1}}})
    with pytest.raises(ConfigError, match="even number"):
        rotation_alignment_path({"procedure": {"rotation-alignment": {"turns": 7}}})
    with pytest.raises(ConfigError, match="calibration_rate_deg_s"):
        self_calibration_path({"procedure": {"self-calibration": {"calibration_rate_deg_s": "x"}}})
    # a faster-than-the-table setting is built but refused by the limit check
    fast = self_calibration_path({"procedure": {"self-calibration":
                                                {"calibration_rate_deg_s": 40}}})
    with pytest.raises(PathLimitError, match="rate 40"):
        fast.check(LIMITS)

"""Path angle/rate histories (found by bisection on the move under way) against the
superposition of every rest-to-rest move computed by bench.nav.trapezoid."""

from __future__ import annotations

import numpy as np
import pytest

from bench.errors import PathLimitError
from bench.nav.trapezoid import move_profile
from bench.path import Path, Step
from drivers.table.base import Axis, AxisLimits
from procedures.alignment_paths import self_calibration_path
from procedures.modulation import modulation_path


def _superposed(path: Path, t: np.ndarray) -> dict:
    out = {ax: (np.zeros_like(t), np.zeros_like(t)) for ax in (Axis.INNER, Axis.OUTER)}
    position = {Axis.INNER: 0.0, Axis.OUTER: 0.0}
    for s in path.steps:
        d = s.value_deg if s.command == "move_by" else s.value_deg - position[s.axis]
        position[s.axis] += d
        a, r = move_profile(t - s.at_s, d, s.max_rate_deg_s, s.max_accel_deg_s2)
        out[s.axis][0][:] += np.where(t >= s.at_s, a, 0.0)
        out[s.axis][1][:] += np.where(t >= s.at_s, r, 0.0)
    return out


@pytest.mark.parametrize("path", [self_calibration_path(), modulation_path(duration_s=3000.0),
                                  Path("mixed", 60.0, [
                                      Step(1.0, Axis.INNER, "move_to", 90.0, 30.0, 30.0),
                                      Step(2.0, Axis.OUTER, "move_by", -45.0, 10.0, 5.0),
                                      Step(10.0, Axis.INNER, "move_to", -30.0, 20.0, 30.0),
                                      Step(40.0, Axis.INNER, "move_by", 0.5, 20.0, 30.0)])])
def test_histories_match_the_superposed_moves(path):
    t = np.linspace(-2.0, path.duration_s + 2.0, 40_001)
    ref = _superposed(path, t)
    inner, outer = path.angles_deg(t)
    w_inner, w_outer = path.rates_deg_s(t)
    assert np.abs(inner - ref[Axis.INNER][0]).max() < 1e-9
    assert np.abs(outer - ref[Axis.OUTER][0]).max() < 1e-9
    assert np.abs(w_inner - ref[Axis.INNER][1]).max() < 1e-9
    assert np.abs(w_outer - ref[Axis.OUTER][1]).max() < 1e-9


def test_limits_are_checked_before_anything_moves():
    limits = {Axis.INNER: AxisLimits(), Axis.OUTER: AxisLimits(travel_deg=(-10.0, 10.0))}
    with pytest.raises(PathLimitError, match="beyond the travel"):
        Path("p", 30.0, [Step(0.0, Axis.OUTER, "move_by", 20.0, 10.0, 10.0)]).check(limits)
    with pytest.raises(PathLimitError, match="starts before the previous move"):
        Path("p", 30.0, [Step(0.0, Axis.INNER, "move_by", 90.0, 10.0, 10.0),
                         Step(5.0, Axis.INNER, "move_by", 90.0, 10.0, 10.0)]).check(limits)

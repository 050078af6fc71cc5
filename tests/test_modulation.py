"""16-position modulation: the path returns, averages C_r^n to zero, cancels scale factor
every 4 steps and constant biases every cycle.

References are independent of the module's bookkeeping: the angle histories come from
``Path.angles_deg`` / ``rates_deg_s`` (the trapezoid profiles the table executes), and the
error integrals are plain numerical quadrature of the strapdown error equation's terms:
a gyro error ``dw^r`` leaves the attitude error ``-int C_r^n dw^r dt`` (method.md,
dphi/dt = ... - C_r^n (dK_G + dG) w_ir^r - C_r^n eps^r); on a static base C_b^n is
constant, so it is enough to integrate C_r^b dw^r.
"""

from __future__ import annotations

import numpy as np
import pytest

from bench.errors import ConfigError
from bench.nav.attitude import DEG, dcm_from_euler, gimbal_dcm, rot_y
from procedures.modulation import (
    modulation_path,
    scale_factor_residual,
    sequence,
    turn_rate_deg_s,
)

TURN_S, DWELL_S = 10.0, 20.0
PERIOD = TURN_S + DWELL_S


def _histories(scheme: str, n_steps: int, per_s: int = 40):
    path = modulation_path(scheme, duration_s=n_steps * PERIOD, turn_s=TURN_S, dwell_s=DWELL_S)
    t = np.linspace(0.0, path.duration_s, int(path.duration_s * per_s) + 1)
    inner, outer = path.angles_deg(t)
    rin, rout = path.rates_deg_s(t)
    return path, t, inner * DEG, outer * DEG, rin * DEG, rout * DEG


def _c_rb(inner, outer):
    return np.array([gimbal_dcm(a, b) for a, b in zip(inner, outer)])


@pytest.mark.parametrize("scheme", ["improved", "classic"])
def test_cycle_returns_to_start_and_turns_are_180(scheme):
    path = modulation_path(scheme, duration_s=16 * PERIOD, turn_s=TURN_S, dwell_s=DWELL_S)
    assert len(path.steps) == 16
    assert all(abs(s.value_deg) == 180.0 for s in path.steps)
    assert all(abs(s.duration_s() - TURN_S) < 1e-9 for s in path.steps)
    assert path.final_angles_deg() == (0.0, 0.0)
    # the ideal trajectory, sampled after the last turn, is back at (0, 0)
    inner, outer = path.angles_deg(np.array([path.duration_s]))
    assert abs(inner[0]) < 1e-9 and abs(outer[0]) < 1e-9


@pytest.mark.parametrize("scheme", ["improved", "classic"])
def test_mean_of_c_rn_over_the_16_dwells_is_zero(scheme):
    path = modulation_path(scheme, duration_s=16 * PERIOD, turn_s=TURN_S, dwell_s=DWELL_S)
    c_bn = dcm_from_euler(1.0 * DEG, 0.5 * DEG, 0.2 * DEG)
    # the middle of each dwell that follows a turn
    mids = np.array([s.at_s + TURN_S + 0.5 * DWELL_S for s in path.steps]) % path.duration_s
    inner, outer = path.angles_deg(mids)
    mean = np.mean([c_bn @ c for c in _c_rb(inner * DEG, outer * DEG)], axis=0)
    assert np.abs(mean).max() < 1e-12


@pytest.mark.parametrize("scheme", ["improved", "classic"])
def test_scale_factor_effect_cancels_every_4_steps(scheme):
    sf = np.array([80.0, -95.0, -120.0]) * 1e-6
    path, t, inner, outer, rin, rout = _histories(scheme, 16)
    c = _c_rb(inner, outer)
    # w_br^r = R_y(inner)^T x outer_rate + y inner_rate
    w_r = np.array([rot_y(a).T @ np.array([ro, 0.0, 0.0]) for a, ro in zip(inner, rout)])
    w_r[:, 1] += rin
    integrand = np.einsum("kij,kj->ki", c, w_r * sf)
    cum = np.concatenate([np.zeros((1, 3)), np.cumsum(
        0.5 * (integrand[1:] + integrand[:-1]) * np.diff(t)[:, None], axis=0)])
    one_turn = np.pi * np.abs(sf).max()
    for k in range(1, 17):
        residual = cum[np.searchsorted(t, k * PERIOD)]
        # the closed form of the module agrees with quadrature after every step
        assert np.allclose(scale_factor_residual(scheme, sf * 1e6, k), residual,
                           atol=1e-6 * one_turn)
        if k % 4 == 0:
            assert np.abs(residual).max() < 1e-6 * one_turn
        elif k % 2 == 1:
            # mid-group the error is there: a turn's worth, so the test can fail
            assert np.abs(residual).max() > 0.5 * np.pi * 80e-6


@pytest.mark.parametrize("scheme", ["improved", "classic"])
def test_constant_biases_cancel_over_each_cycle(scheme):
    path, t, inner, outer, _, _ = _histories(scheme, 32)
    c = _c_rb(inner, outer)
    eps = np.array([0.02, 0.01, -0.015])  # any constant r-frame bias
    integrand = c @ eps
    for cycle in (1, 2):
        sel = (t >= (cycle - 1) * 16 * PERIOD) & (t <= cycle * 16 * PERIOD)
        total = np.trapezoid(integrand[sel], t[sel], axis=0)
        # against the unmodulated effect eps * T, it is gone (quadrature error only)
        assert np.abs(total).max() < 1e-6 * np.abs(eps).max() * 16 * PERIOD
    # but not over half a cycle: the cancellation is a property of the whole sequence
    half = t <= 4 * PERIOD + DWELL_S
    assert (np.abs(np.trapezoid(integrand[half], t[half], axis=0)).max()
            > 0.1 * np.abs(eps).max() * t[half][-1])


def test_bad_settings_are_named():
    with pytest.raises(ConfigError, match="nav.scheme"):
        sequence("spiral")
    with pytest.raises(ConfigError, match="turn_s"):
        turn_rate_deg_s(2.0, 20.0)
    assert abs(turn_rate_deg_s(10.0, 20.0) - 20.0) < 1e-12  # 180/20 + 20/20 = 10 s

"""The alignment chain's noise model against the simulated world it is meant to describe:
the base velocity per n axis (sway and vibration) and the wander of the bias instability.
The references are the world's own truth (World.truth_at) and the closed form of a
first-order Gauss-Markov process, not the filter."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg

from bench.nav.attitude import dcm_from_euler
from bench.simulate import resolved_cfg
from drivers.sim.scenario import SimSettings
from drivers.sim.world import World
from procedures.chain_filter import ACCEL_BIAS, ACCEL_GM, FilterModel
from procedures.chain_settings import chain_settings, sway_lines

NAME = "self-calibration"


def _model(scenario: str) -> tuple[dict, FilterModel]:
    cfg = resolved_cfg(scenario, sim={"seed": 1})
    model = FilterModel(chain_settings(cfg, NAME), 200.0, True, sway_lines(cfg, NAME))
    att = cfg["sim"]["attitude"]
    model.set_base_attitude(dcm_from_euler(*np.radians(
        [att["heading_deg"], att["pitch_deg"], att["roll_deg"]])))
    return cfg, model


def test_base_velocity_per_axis_matches_the_disturbed_world():
    # the filter's rms velocity per n axis (sway oscillator and white vibration) against
    # the world's true IMU velocity over 300 s: within 10 % on every axis. A model that
    # gives every axis the 3-D rms of the sway and of the vibration is 30-150 % high.
    cfg, model = _model("disturbed")
    st = chain_settings(cfg, NAME)
    world = World(SimSettings.from_config(cfg))
    t = np.arange(0.0, 300.0, 0.05)
    vel_mm_s = np.array([world.truth_at(x).vel_n for x in t]) * 1e3
    truth = np.sqrt(np.mean(vel_mm_s**2, axis=0))
    model_rms = np.sqrt(model.base_sigma**2 + (st.zero_velocity_sigma_mps * 1e3) ** 2)
    assert np.all(np.abs(model_rms / truth - 1.0) < 0.10), (model_rms, truth)
    # north sees the 9 s pitch sway, east the 7 s roll sway (heading 1 deg, lever up)
    assert 2 * math.pi / model.w0[0] == pytest.approx(9.0, rel=0.05)
    assert 2 * math.pi / model.w0[2] == pytest.approx(7.0, rel=0.05)


def _bias_increment_var(model: FilterModel, t_s: float) -> float:
    """var(b(t) - b(0)) of the accel bias x under the filter's model (ug^2): the state
    (b - b(0), m) starts at (0, m(0)), m(0) of the stationary variance."""
    idx = np.r_[ACCEL_BIAS.start, ACCEL_GM.start]
    f = model.f_ext[np.ix_(idx, idx)]
    q = model.q[np.ix_(idx, idx)]
    p0 = np.diag([0.0, model.gm_sigma[ACCEL_GM.start] ** 2])
    a = np.zeros((4, 4))   # Van Loan: exp([[-F, Q], [0, F^T]] t)
    a[:2, :2], a[:2, 2:], a[2:, 2:] = -f, q, f.T
    e = scipy.linalg.expm(a * t_s)
    phi = e[2:, 2:].T
    p_t = phi @ p0 @ phi.T + phi @ e[:2, 2:]
    return float(p_t[0, 0])


def test_bias_wander_is_the_gauss_markov_of_the_sensor():
    # realistic: 5 ug, tau 300 s. The filter's increment variance over the 350 s of
    # calibration equals the closed form 2 sigma^2 (1 - exp(-T / tau)) to 1 %; the random
    # walk of the same short-term strength would give 2 sigma^2 T / tau (x 1.69)
    _, model = _model("realistic")
    sigma, tau, t = 5.0, 300.0, 350.0
    closed = 2.0 * sigma**2 * (1.0 - math.exp(-t / tau))
    got = _bias_increment_var(model, t)
    assert abs(got / closed - 1.0) < 0.01, (got, closed)
    assert 2.0 * sigma**2 * t / tau / closed > 1.6

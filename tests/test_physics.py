"""The strapdown against physics: analytic increments, textbook error solutions, paper eqs.

Increments come from ``tests/_motion.py`` (closed-form static base and constant-rate
gimbal motion, Gauss-Legendre quadrature), independent of the simulator.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from _motion import GimbalMotion, gimbal_increments, static_increments, true_c_rn
from scipy.integrate import solve_ivp

from bench.nav import earth
from bench.nav import error_model as em
from bench.nav.attitude import ARCSEC, DEG, attitude_error, dcm_from_euler
from bench.nav.imu_errors import DEG_H, PPM, ImuErrors
from bench.nav.strapdown import NavState, navigate

RATE = 200.0
DT = 1.0 / RATE
LAT = 39.9 * DEG
LON = 116.4 * DEG
H = 50.0
C_PAPER = dcm_from_euler(1 * DEG, 0.5 * DEG, 0.2 * DEG)


def _max_att_err_arcsec(tr, c_true_of_t) -> float:
    return max(float(np.max(np.abs(attitude_error(tr.c_rn(i), c_true_of_t(tr.time_s[i])))))
               for i in range(len(tr))) / ARCSEC


def test_static_one_hour_height_held_exact_increments():
    n = int(3600 * RATE)
    dth, dv = static_increments(C_PAPER, LAT, H, n, RATE)
    final, tr = navigate(NavState.at_rest(C_PAPER, LAT, LON, H), dth, dv, RATE,
                         record_every=2000)
    assert np.max(np.abs(tr.vel_n)) < 1e-4
    assert _max_att_err_arcsec(tr, lambda t: C_PAPER) < 0.01
    assert abs(final.lat_rad - LAT) * earth.SEMI_MAJOR_M < 0.1
    assert final.height_m == H


def _rotating(minutes: float):
    motion = GimbalMotion([(60.0 * minutes, 60 * DEG, 40 * DEG)])
    n = int(60 * minutes * RATE)
    dth, dv = gimbal_increments(motion, C_PAPER, LAT, H, n, RATE)
    st = NavState.at_rest(true_c_rn(motion, C_PAPER, 0.0), LAT, LON, H)
    return motion, st, dth, dv


def test_both_axes_turning_ten_minutes_perfect_sensors():
    """Inner 60 deg/s, outer 40 deg/s: coning is real; with the correction < 1", < 0.01 m/s."""
    motion, st, dth, dv = _rotating(10.0)
    truth = lambda t: true_c_rn(motion, C_PAPER, t)
    _, tr = navigate(st, dth, dv, RATE, record_every=400)
    att_on = _max_att_err_arcsec(tr, truth)
    vel_on = float(np.max(np.abs(tr.vel_n)))
    assert att_on < 1.0 and vel_on < 0.01
    _, tr_off = navigate(st, dth, dv, RATE, record_every=400, coning=False)
    att_off = _max_att_err_arcsec(tr_off, truth)
    assert att_off > 10.0 and att_off > 100 * att_on     # fails by a wide margin


def _static_bias_runs(c_rn: np.ndarray, eps_rad_s: np.ndarray, seconds: float, every: int):
    n = int(seconds * RATE)
    dth, dv = static_increments(c_rn, LAT, H, n, RATE)
    st = NavState.at_rest(c_rn, LAT, LON, H)
    errors = ImuErrors(gyro_drift_deg_h=eps_rad_s / DEG_H)
    dth_m, dv_m = errors.apply(dth, dv, DT)
    _, ref = navigate(st, dth, dv, RATE, record_every=every)
    _, bad = navigate(st, dth_m, dv_m, RATE, record_every=every)
    err = np.array([em.nav_error(bad.state(i), ref.state(i)) for i in range(len(bad))])
    return bad.time_s, err


@pytest.mark.slow
def test_constant_gyro_bias_matches_linear_error_model_over_two_hours():
    """Same F the filters use, height held (dVu, dh removed), integrated by solve_ivp."""
    eps = np.array([0.02, 0.01, -0.015]) * DEG_H
    t, err = _static_bias_runs(C_PAPER, eps, 7200.0, 12000)
    f_r = C_PAPER.T @ -earth.gravity_n(LAT, H)
    w_r = C_PAPER.T @ earth.earth_rate_n(LAT)
    F = em.system_matrix(C_PAPER, w_r, f_r, np.zeros(3), LAT, H)
    keep = np.r_[0, 1, 2, 3, 5, 6, 8, em.GYRO_DRIFT]
    Fk = F[np.ix_(keep, keep)]
    x0 = np.zeros(len(keep))
    x0[7:10] = eps
    sol = solve_ivp(lambda _t, x: Fk @ x, (0.0, t[-1]), x0, t_eval=t, rtol=1e-10,
                    atol=1e-16, method="DOP853")
    lin = sol.y.T[:, 0:7]
    got = err[:, [0, 1, 2, 3, 5, 6, 8]]
    for j, name in enumerate(["phi_n", "phi_u", "phi_e", "dVn", "dVe", "dLat", "dLon"]):
        peak = np.max(np.abs(lin[:, j]))
        assert np.max(np.abs(got[:, j] - lin[:, j])) <= 0.05 * peak, name


def test_east_gyro_bias_follows_single_channel_schuler_solution():
    """Heading 90 deg puts r's x east. Textbook north channel with Earth rate left out:
    dphi_e/dt = -dVn/R - eps, ddVn/dt = g phi_e  =>  dVn = -eps R (1 - cos ws t),
    phi_e = -eps sin(ws t)/ws, ws = sqrt(g/R), R = RM + h."""
    c = dcm_from_euler(90 * DEG, 0.0, 0.0)
    eps = 0.01 * DEG_H
    t, err = _static_bias_runs(c, np.array([eps, 0.0, 0.0]), 1800.0, 2000)
    r = earth.radii(LAT)[0] + H
    ws = math.sqrt(earth.gravity(LAT, H) / r)
    dvn = -eps * r * (1 - np.cos(ws * t))
    phie = -eps * np.sin(ws * t) / ws
    assert np.max(np.abs(err[:, 3] - dvn)) <= 0.05 * np.max(np.abs(dvn))
    assert np.max(np.abs(err[:, 2] - phie)) <= 0.05 * np.max(np.abs(phie))


# --- paper sawtooth (eq. 4-8) and eq. 12 ----------------------------------------------
#
# Derivation in our convention (C_est = (I - [phi x]) C_true, n = N-U-E, f^n = (0, g, 0)),
# differencing a run with the error against one without, Earth rate and Schuler left out:
#   dphi/dt = -C_r^n dw^r,   ddV/dt = f^n x phi = (g phi_e, 0, -g phi_n).
# Turn about north at rate w (outer axis, heading 0): C_r^n = R_x(w t).
# * only dKgx: dw^r = (dKgx w, 0, 0) -> phi_n = -dKgx w t,
#   dVe = +dKgx w g t^2 / 2; after +360 deg (t = 2 pi/|w|): dVe = 2 pi^2 dKgx g / w.
#   Odd in w: a -360 deg turn gives the opposite dVe and, run after the +360, unwinds
#   phi_n back to zero.
# * only dKgyx: dw^r = (0, dKgyx w, 0) -> C dw = dKgyx w (0, cos wt, sin wt),
#   phi = -dKgyx (0, sin wt, 1 - cos wt), dVn = -dKgyx g (w t - sin w t) / w;
#   after a full turn phi is back to zero and dVn = -2 pi dKgyx g / |w|. This term is
#   even in w: a -360 deg turn gives the same dVn (paper eq. 6 evaluated at w t = -2 pi
#   agrees; only its closed form with a signed w suggests otherwise).
# * only dKgzx: dVn = -dKgzx g (1 - cos w t) / w.
# The magnitudes are the paper's; its eq. 5 has the opposite sign to f^n x phi.
# Turn about up at rate w (inner axis): w_ir^r_y = w + w_ieU, C_r^n keeps y up, so
# only dKgy gives phi_u = -dKgy (w + w_ieU) t = -dKgy (w + w_ieU) 2 pi / |w| (eq. 12).

W_TURN = 10 * DEG
T_TURN = 2 * math.pi / W_TURN          # 36 s = 7200 samples exactly
G = earth.gravity(LAT, H)


def _turn_difference(errors: ImuErrors, segments, about: str):
    """Nav error (with - without) at every recorded sample of a constant-rate turn."""
    if about == "north":
        motion = GimbalMotion([(d, 0.0, w) for d, w in segments])
    else:
        motion = GimbalMotion([(d, w, 0.0) for d, w in segments])
    n = int(round(sum(d for d, _ in segments) * RATE))
    c_bn = np.eye(3)
    dth, dv = gimbal_increments(motion, c_bn, LAT, H, n, RATE)
    st = NavState.at_rest(c_bn, LAT, LON, H)
    _, ref = navigate(st, dth, dv, RATE, record_every=200)
    dth_m, dv_m = errors.apply(dth, dv, DT)
    _, bad = navigate(st, dth_m, dv_m, RATE, record_every=200)
    err = np.array([em.nav_error(bad.state(i), ref.state(i)) for i in range(len(bad))])
    return bad.time_s, err


def test_sawtooth_scale_factor_x_turn_about_north():
    dkgx = 80 * PPM
    e = ImuErrors(gyro_scale_factor_ppm=[80.0, 0, 0])
    t, err = _turn_difference(e, [(T_TURN, W_TURN)], "north")
    expect = dkgx * W_TURN * G * t**2 / 2
    assert abs(expect[-1] - 2 * math.pi**2 * dkgx * G / W_TURN) < 1e-12
    assert np.max(np.abs(err[:, 5] - expect)) <= 0.02 * abs(expect[-1])
    assert abs(err[-1, 0] + dkgx * 2 * math.pi) <= 0.02 * dkgx * 2 * math.pi
    # -360 deg: opposite dVe
    _, err_neg = _turn_difference(e, [(T_TURN, -W_TURN)], "north")
    assert abs(err_neg[-1, 5] + expect[-1]) <= 0.02 * abs(expect[-1])
    # +360 then -360: the attitude error unwinds
    _, both = _turn_difference(e, [(T_TURN, W_TURN), (T_TURN, -W_TURN)], "north")
    assert abs(both[-1, 0]) <= 0.02 * dkgx * 2 * math.pi


def test_sawtooth_misalignment_yx_turn_about_north():
    dkgyx = 25 * ARCSEC
    e = ImuErrors(gyro_misalignment_arcsec=[0, 0, 25.0, 0, 0, 0])
    t, err = _turn_difference(e, [(T_TURN, W_TURN)], "north")
    wt = W_TURN * t
    expect = -dkgyx * G * (wt - np.sin(wt)) / W_TURN
    full = -2 * math.pi * dkgyx * G / W_TURN
    assert abs(expect[-1] - full) < 1e-12
    assert np.max(np.abs(err[:, 3] - expect)) <= 0.02 * abs(full)
    assert np.max(np.abs(err[:, 2] + dkgyx * (1 - np.cos(wt)))) <= 0.02 * 2 * dkgyx
    _, err_neg = _turn_difference(e, [(T_TURN, -W_TURN)], "north")
    assert abs(err_neg[-1, 3] - full) <= 0.02 * abs(full)       # even in w


def test_sawtooth_misalignment_zx_turn_about_north():
    dkgzx = 25 * ARCSEC
    e = ImuErrors(gyro_misalignment_arcsec=[0, 0, 0, 0, 25.0, 0])
    t, err = _turn_difference(e, [(T_TURN, W_TURN)], "north")
    expect = -dkgzx * G * (1 - np.cos(W_TURN * t)) / W_TURN
    assert np.max(np.abs(err[:, 3] - expect)) <= 0.02 * np.max(np.abs(expect))


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_eq12_scale_factor_y_turn_about_up(sign):
    dkgy = -95 * PPM
    e = ImuErrors(gyro_scale_factor_ppm=[0, -95.0, 0])
    w = sign * W_TURN
    _, err = _turn_difference(e, [(T_TURN, w)], "up")
    w_ie_u = earth.EARTH_RATE_RAD_S * math.sin(LAT)
    expect = -dkgy * (w + w_ie_u) * 2 * math.pi / abs(w)
    assert abs(err[-1, 1] - expect) <= 0.02 * abs(expect)


# --- with the simulated world (drivers/sim) --------------------------------------------

def test_world_both_axes_turning_ten_minutes_perfect_sensors():
    """The simulator's increments (real trapezoidal spin-up) through the strapdown:
    attitude < 1" and velocity < 0.01 m/s against the world's truth; coning off fails."""
    from dataclasses import replace

    import drivers.sim.world as world_mod
    from drivers.sim.scenario import SimSettings
    from drivers.table.base import Axis, AxisLimits

    perfect = replace(SimSettings.from_config({}), errors=ImuErrors(),
                      table_limits=AxisLimits(100.0, 50.0))
    world = world_mod.World(perfect)
    t0 = world.truth_now()
    st = NavState(t0.c_rn, t0.vel_n, t0.lat_rad, t0.lon_rad, t0.height_m)
    world.enable(Axis.INNER)
    world.enable(Axis.OUTER)
    world.set_rate(Axis.INNER, 60.0, select_mode=True)
    world.set_rate(Axis.OUTER, 40.0, select_mode=True)
    parts = [world.step(12000) for _ in range(10)]
    dth = np.concatenate([p.dtheta_rad for p in parts])
    dv = np.concatenate([p.dv_mps for p in parts])
    c_true = np.concatenate([p.c_rn for p in parts])
    v_true = np.concatenate([p.vel_n for p in parts])
    assert abs(parts[-1].inner_deg[-1] - 60.0 * 600) < 60.0   # really turning
    results = {}
    for coning in (True, False):
        _, tr = navigate(st, dth, dv, RATE, record_every=400, coning=coning)
        k = tr.index[1:] - 1            # row i is the state at the end of slot index-1
        att = max(float(np.max(np.abs(attitude_error(tr.c_rn(i + 1), c_true[j]))))
                  for i, j in enumerate(k)) / ARCSEC
        vel = float(np.max(np.abs(tr.vel_n[1:] - v_true[k])))
        results[coning] = (att, vel)
    assert results[True][0] < 1.0 and results[True][1] < 0.01
    assert results[False][0] > 100 * results[True][0] and results[False][0] > 10.0

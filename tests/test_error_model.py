"""IMU error model identity and the linear error model F against the strapdown itself.

The F test is the proof of every sign in F: each error state is perturbed alone, in
the initial navigation state or in the sensor data, the strapdown is run with and
without it, and the difference of the two solutions after 40 s is compared with the
transition matrix of F integrated along the unperturbed solution.
"""

from __future__ import annotations

import numpy as np
import pytest
from _motion import GimbalMotion, gimbal_increments

from bench.nav import error_model as em
from bench.nav.attitude import ARCSEC, DEG, dcm_from_euler, quat_to_dcm, rotvec_to_dcm
from bench.nav.earth import G0_MPS2, SEMI_MAJOR_M
from bench.nav.imu_errors import PAPER_ERRORS, ImuErrors, misalignment_matrix
from bench.nav.strapdown import NavState, navigate

RATE = 200.0
LAT = 39.9 * DEG
H = 50.0


def test_apply_then_compensate_is_identity():
    rng = np.random.default_rng(7)
    big = ImuErrors(gyro_scale_factor_ppm=[800, -950, -1200],
                    gyro_misalignment_arcsec=[150, 180, -300, 200, 250, -150],
                    gyro_drift_deg_h=[2.0, 1.0, -1.5], accel_bias_ug=[800, 950, 700],
                    accel_scale_factor_ppm=[680, -750, 1000],
                    accel_misalignment_arcsec=[20, 100, -120])
    dth = rng.normal(0, 0.01, (1000, 3))
    dv = rng.normal(0, 0.05, (1000, 3))
    for errors in (PAPER_ERRORS, big):
        g, a = errors.apply(dth, dv, 1 / RATE)
        g2, a2 = errors.compensate(g, a, 1 / RATE)
        assert np.max(np.abs(g2 - dth)) <= 1e-12 * np.max(np.abs(dth))
        assert np.max(np.abs(a2 - dv)) <= 1e-12 * np.max(np.abs(dv))


def test_apply_matches_hand_written_convention():
    # only dKgyx = 10": a true x rate leaks into the measured y axis by 10"
    e = ImuErrors(gyro_misalignment_arcsec=[0, 0, 10.0, 0, 0, 0])
    g, _ = e.apply(np.array([[1.0, 0.0, 0.0]]), np.zeros((1, 3)), 0.005)
    np.testing.assert_allclose(g[0], [1.0, 10 * ARCSEC, 0.0], rtol=0, atol=1e-18)
    e = ImuErrors(accel_misalignment_arcsec=[0, 0, -12.0], accel_bias_ug=[0, 0, 70.0])
    _, a = e.apply(np.zeros((1, 3)), np.array([[0.0, 2.0, 0.0]]), 0.5)
    np.testing.assert_allclose(a[0], [0, 2.0, -24 * ARCSEC + 35 * 9.80665e-6], atol=1e-18)
    m = misalignment_matrix(np.arange(1.0, 7.0), ("xy", "xz", "yx", "yz", "zx", "zy"))
    assert m[0, 1] == 1 * ARCSEC and m[2, 1] == 6 * ARCSEC and m[1, 0] == 3 * ARCSEC


def test_state_vector_round_trip_and_names():
    x = em.errors_to_state(PAPER_ERRORS)
    back = em.state_to_errors(x)
    for key, value in PAPER_ERRORS.to_dict().items():
        for k, v in value.items():
            assert abs(back.to_dict()[key][k] - v) <= 1e-12 * max(1.0, abs(v))
    assert em.NAMES[em.GYRO_MIS[2]] == "dKgyx" and em.NAMES[em.ACC_MIS[2]] == "dKazy"
    assert len(em.NAMES) == em.N_STATES == 30
    with pytest.raises(ValueError, match="21 sensor states"):
        em.state_to_errors(np.zeros(5))


def test_discrete_transition_series_matches_expm():
    rng = np.random.default_rng(1)
    F = rng.normal(0, 1e-3, (30, 30))
    np.testing.assert_allclose(em.discrete_transition(F, 0.5, order=4),
                               em.discrete_transition(F, 0.5), atol=1e-14)
    with pytest.raises(ValueError, match="dt_s"):
        em.discrete_transition(F, -1.0)


# --- F against the strapdown ---------------------------------------------------------

T_S = 40.0
N = int(T_S * RATE)
C_BN = dcm_from_euler(30 * DEG, 2 * DEG, -1 * DEG)
MOTION = GimbalMotion([(T_S, 9 * DEG, -6 * DEG)], inner0_rad=0.3, outer0_rad=0.2)
VEL0 = np.array([15.0, 0.0, -10.0])


@pytest.fixture(scope="module")
def reference():
    dth, dv = gimbal_increments(MOTION, C_BN, LAT, H, N, RATE)
    st = NavState(C_BN @ MOTION.c_rb(0.0), VEL0, LAT, 1.0, H)
    final, tr = navigate(st, dth, dv, RATE, hold_height=False)
    # transition matrix along the reference, F at the middle of each sample
    phi = np.eye(30)
    dt = 1 / RATE
    for k in range(N):
        c = 0.5 * (quat_to_dcm(tr.q_rn[k]) + quat_to_dcm(tr.q_rn[k + 1]))
        F = em.system_matrix(c, dth[k] / dt, dv[k] / dt,
                             0.5 * (tr.vel_n[k] + tr.vel_n[k + 1]),
                             0.5 * (tr.lat_rad[k] + tr.lat_rad[k + 1]), tr.height_m[k])
        phi = em.discrete_transition(F, dt, order=2) @ phi
    return st, dth, dv, final, phi


# (state index, perturbation in SI)
PERTURB = [(0, 2e-5), (1, 2e-5), (2, 2e-5), (3, 0.05), (4, 0.02), (5, 0.05),
           (6, 2e-6), (7, 20.0), (8, 2e-6),
           (9, 2e-3), (10, 2e-3), (11, 2e-3), (12, 2e-6), (13, 2e-6), (14, 2e-6),
           (15, 2e-3), (16, 2e-3), (17, 2e-3)] + [(i, 2e-3) for i in range(18, 30)]


def _perturbed_run(st, dth, dv, index, value):
    st = st.copy()
    x = np.zeros(30)
    x[index] = value
    if index < 3:
        st.c_rn = rotvec_to_dcm(-x[0:3]) @ st.c_rn      # C_est = (I - [phi x]) C
    elif index < 6:
        st.vel_n = st.vel_n + x[3:6]
    elif index < 9:
        st.lat_rad += x[6]
        st.height_m += x[7]
        st.lon_rad += x[8]
    else:
        errors = em.state_to_errors(x)
        dth, dv = errors.apply(dth, dv, 1 / RATE)
    final, _ = navigate(st, dth, dv, RATE, hold_height=False)
    return final, x


@pytest.mark.parametrize("index,value", PERTURB, ids=[em.NAMES[i] for i, _ in PERTURB])
def test_error_model_predicts_strapdown_difference(reference, index, value):
    st, dth, dv, final_ref, phi = reference
    final, x0 = _perturbed_run(st, dth, dv, index, value)
    got = em.nav_error(final, final_ref)
    pred = (phi @ x0)[0:9]
    # weight to comparable units (m/s-equivalent) so every component counts
    w = np.array([G0_MPS2 * T_S] * 3 + [1.0] * 3
                 + [SEMI_MAJOR_M / T_S, 1.0 / T_S, SEMI_MAJOR_M / T_S])
    scale = np.linalg.norm(w * pred)
    assert scale > 0
    assert np.linalg.norm(w * (got - pred)) <= 0.01 * scale, (got, pred)

"""Kalman machinery: analytic scalar cases, the compiled update against the numpy
reference, the compiled F against bench/nav/error_model.py, divergence checks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bench.errors import FilterDiverged
from bench.nav import _chain_loop as cl
from bench.nav import error_model as em
from bench.nav._chain_f import _accumulate
from bench.nav.attitude import dcm_from_euler, quat_to_dcm
from bench.nav.kalman import check_covariance, discrete_transition, joseph_update, propagate
from procedures._chain import CALIBRATION_IDX, SCALE


def test_random_constant_variance_is_p0_r_over_r_plus_k_p0():
    # estimating a constant from k unit-noise measurements: P_k = P0 R / (R + k P0)
    p0, r = 4.0, 0.25
    x, p = np.zeros(1), np.array([[p0]])
    for k in range(1, 51):
        x, p, _ = joseph_update(x, p, np.array([1.0]), np.array([[1.0]]), np.array([[r]]))
        assert p[0, 0] == pytest.approx(p0 * r / (r + k * p0), rel=1e-12)
    assert x[0] == pytest.approx(50 * p0 / (r + 50 * p0), rel=1e-12)


def test_transition_of_a_double_integrator_is_exact():
    f = np.array([[0.0, 1.0], [0.0, 0.0]])
    phi = discrete_transition(f, 0.5)
    assert np.allclose(phi, [[1.0, 0.5], [0.0, 1.0]])
    p = propagate(np.eye(2), phi, np.array([0.0, 2.0]), 0.5)
    assert np.allclose(p, [[1.25, 0.5], [0.5, 2.0]])


def test_compiled_update_matches_joseph_reference():
    rng = np.random.default_rng(7)
    n = CALIBRATION_IDX.size
    a = rng.normal(size=(n, n))
    p = a @ a.T + n * np.eye(n)
    s = np.zeros(10)
    s[0] = 1.0
    s[4:7] = [0.003, -0.002, 0.001]  # velocity: the zero-velocity innovation
    s[7] = 0.7
    est, comp = np.zeros(cl.N_EXT), np.zeros(18)
    r_var = 0.7
    p_ref = p.copy()
    h = np.zeros((3, n))
    h[0, 3], h[1, 4], h[2, 5] = 1.0, 1.0, 1.0
    z = s[4:7] / SCALE[3:6]
    x_ref, p_ref, _ = joseph_update(np.zeros(n), p_ref, z, h, np.eye(3) * r_var)
    status = cl._update(p, s, est, comp, CALIBRATION_IDX, SCALE, r_var, 1e9, 1.0,
                        np.zeros(3), np.zeros(n, np.bool_))
    assert status == cl.OK
    assert np.allclose(p, p_ref, rtol=1e-9, atol=1e-9)
    # feedback: velocity corrected by the estimated dV, parameters accumulate
    assert np.allclose(s[4:7], [0.003, -0.002, 0.001] - x_ref[3:6] * 1e-3)
    assert np.allclose(est[CALIBRATION_IDX[6:]], x_ref[6:] * SCALE[CALIBRATION_IDX[6:]])


def test_compiled_f_matches_error_model():
    # one filter step at constant C_r^n, w, f: the accumulated F equals error_model's F
    c = dcm_from_euler(0.3, 0.1, -0.2)
    w_r = np.array([0.2, -0.1, 0.3])
    f_r = c.T @ np.array([0.3, 9.8, -0.2])
    dt, n = 0.005, 4
    acc = np.zeros((3, 19))
    for _ in range(n):
        _accumulate(acc, c, *(w_r * dt), *(f_r * dt), dt)
    acc[:, 18] = c @ f_r * dt * n
    s = np.zeros(10)
    s[0:4] = [1.0, 0.0, 0.0, 0.0]
    s[7], s[9] = 0.7, 50.0
    f_mine = cl.build_f(s, acc, n * dt, 1.0)
    f_ref = em.system_matrix(c, w_r, f_r, np.zeros(3), 0.7, 50.0)
    assert np.allclose(f_mine[:, 9:], f_ref[:, 9:], rtol=1e-12, atol=1e-15)
    assert np.allclose(f_mine[0:6, 0:6], f_ref[0:6, 0:6], rtol=1e-12, atol=1e-15)
    assert np.allclose(f_mine[0:6, 6:9], f_ref[0:6, 6:9], rtol=1e-6, atol=1e-15)
    assert quat_to_dcm(s[0:4]).shape == (3, 3)


def test_check_covariance_names_the_problem():
    names = ["a", "b"]
    check_covariance(np.array([[1.0, 0.5], [0.5, 1.0]]), names, "test", 1.0)
    with pytest.raises(FilterDiverged, match="variance of b"):
        check_covariance(np.array([[1.0, 0.0], [0.0, -1e-3]]), names, "test", 1.0)
    with pytest.raises(FilterDiverged, match="not positive definite"):
        check_covariance(np.array([[1.0, 2.0], [2.0, 1.0]]), names, "test", 1.0)
    with pytest.raises(FilterDiverged, match="not finite"):
        check_covariance(np.array([[math.nan, 0.0], [0.0, 1.0]]), names, "test", 1.0)
    # the threshold is a correlation eigenvalue of -1e-9: singular passes, below fails
    check_covariance(np.array([[1.0, 1.0], [1.0, 1.0]]), names, "test", 1.0)
    with pytest.raises(FilterDiverged, match="smallest correlation eigenvalue -1e-07"):
        check_covariance(np.array([[1.0, 1.0 + 1e-7], [1.0 + 1e-7, 1.0]]), names, "test", 1.0)


def test_innovation_gate_returns_status():
    p = np.eye(CALIBRATION_IDX.size)
    s = np.zeros(10)
    s[0], s[4] = 1.0, 10.0  # 10 m/s: 1e4 mm/s against a sigma of ~1.4 mm/s
    status = cl._update(p, s, np.zeros(cl.N_EXT), np.zeros(18), CALIBRATION_IDX, SCALE, 1.0,
                        100.0, 1.0, np.zeros(3), np.zeros(CALIBRATION_IDX.size, np.bool_))
    assert status == cl.INNOVATION



def test_a_divergence_ends_a_run_as_a_fault():
    # bench.nav's errors are its own (no exit codes); the application maps them to exit 4
    from bench.errors import exit_code_of
    from bench.nav.errors import NavError
    from bench.outcome import classify

    exc = FilterDiverged("calibration filter: covariance is not positive definite")
    assert isinstance(exc, NavError)
    assert exit_code_of(exc) == 4
    assert classify(exc) == ("failed", 4)
    assert exit_code_of(ValueError("a bug")) is None


def test_the_compiled_loops_read_the_error_model_layout():
    """The chain loop's scale-factor and misalignment slots are the error model's."""
    from bench.nav import error_model as em

    assert list(em.GYRO_SF) == list(range(cl.GYRO_SF_AT, cl.GYRO_SF_AT + 3))
    assert list(em.ACC_SF) == list(range(cl.ACCEL_SF_AT, cl.ACCEL_SF_AT + 3))
    assert list(em.GYRO_MIS) == list(range(cl.GYRO_MIS_AT, cl.GYRO_MIS_AT + 6))
    assert list(em.ACC_MIS) == list(range(cl.ACCEL_MIS_AT, cl.ACCEL_MIS_AT + 3))
    assert cl.GYRO_MIS_IJ == em._GYRO_MIS_IJ and cl.ACCEL_MIS_IJ == em._ACC_MIS_IJ


def test_zupt_gain_solves_the_innovation_system_like_lapack():
    """The zero-velocity filter's gain K = P H^T S^-1, written out in the compiled loop,
    against numpy's LAPACK solve, on well- and badly-scaled innovation covariances and
    one that needs a row swap."""
    from bench.nav._zupt_loop import _gain

    rng = np.random.default_rng(20261216)
    cases = []
    for scale in (1e-12, 1e-4, 1.0, 1e6):
        m = rng.normal(size=(3, 3))
        cases.append(scale * (m @ m.T + 0.05 * np.eye(3)))
    cases.append(np.array([[1e-9, 1.0, 0.0], [1.0, 2.0, 0.5], [0.0, 0.5, 3.0]]))
    for sv in cases:
        ph = rng.normal(size=(27, 3)) * np.abs(sv).max()
        ref = np.linalg.solve(sv, ph.T).T
        got = _gain(sv, ph)
        assert got.shape == ref.shape
        np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-12 * np.abs(ref).max())


def _dense_propagation(p: np.ndarray, ft: np.ndarray, q: np.ndarray, t_s: float) -> np.ndarray:
    """The reference: Phi P Phi^T + Q t_s as three dense products (bench.nav.kalman's
    transition), symmetrised."""
    phi = discrete_transition(ft / t_s, t_s)
    pn = phi @ p @ phi.T + q * t_s
    return 0.5 * (pn + pn.T)


def test_sparse_covariance_propagation_matches_the_dense_products():
    """The compiled propagation sums over the nonzeros of F t only; on every sparsity
    (none, some rows, rows of one term, all zero) it is the dense Phi P Phi^T + Q t."""
    from bench.nav._chain_f import propagate_covariance

    rng = np.random.default_rng(20261217)
    n, t_s = 33, 0.02
    for case in ("dense", "rows", "single", "zero"):
        a = rng.normal(size=(n, n))
        p = a @ a.T + n * np.eye(n)
        b = rng.normal(size=(n, n))
        q = b @ b.T
        ft = rng.normal(size=(n, n)) * t_s
        if case == "rows":  # the error model's shape: most rows without dynamics
            ft[rng.permutation(n)[:20]] = 0.0
        elif case == "single":  # the Gauss-Markov rows: one term each
            ft[:, :] = 0.0
            for i in rng.permutation(n)[:12]:
                ft[i, rng.integers(n)] = -t_s / 50.0
        elif case == "zero":
            ft[:, :] = 0.0
        mine = p.copy()
        propagate_covariance(mine, ft, q, t_s)
        ref = _dense_propagation(p, ft, q, t_s)
        assert np.allclose(mine, ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max()), case
        assert np.array_equal(mine, mine.T), case


def test_the_chains_propagation_matches_the_dense_reference_on_its_own_model():
    """One filter step of the chain's own 33-state calibration model (27 states and six
    Gauss-Markov parts): its F from the accumulated increments, its shaping dynamics and
    noise, the propagation against the dense reference."""
    from bench.settings.procedures import SelfCalibration
    from procedures.chain_filter import FilterModel

    fm = FilterModel(SelfCalibration(bias_tau_s=600.0), 200.0, True)
    idx = fm.first_idx
    assert idx.size == 33
    p = fm.initial_p(idx)
    q, f_ext = fm.q[np.ix_(idx, idx)], fm.f_ext[np.ix_(idx, idx)]
    c = dcm_from_euler(0.3, 0.1, -0.2)
    acc = np.zeros((3, 19))
    dt, k = 0.005, 4
    for _ in range(k):
        _accumulate(acc, c, 0.001, -0.0005, 0.0015, 0.0003, 0.049, -0.001, dt)
    acc[:, 18] = c @ np.array([0.0003, 0.049, -0.001]) * k
    s = np.zeros(10)
    s[0], s[7], s[9] = 1.0, 0.7, 50.0
    t_s = k * dt
    f30 = cl.build_f(s, acc, t_s, 1.0)
    sc = SCALE[idx]
    ft = f_ext * t_s
    sup = idx < cl.N_SUPER
    ratio = sc[sup][None, :] / sc[sup][:, None]  # the covariance's scaled units
    ft[np.ix_(sup, sup)] += f30[np.ix_(idx[sup], idx[sup])] * ratio * t_s
    mine = p.copy()
    cl._propagate(mine, s, np.zeros(cl.N_EXT), acc, t_s, 1.0, idx, SCALE, q, f_ext,
                  cl.nonzeros(f_ext))
    ref = _dense_propagation(p, ft, q, t_s)
    assert np.allclose(mine, ref, rtol=1e-12, atol=1e-13 * np.abs(ref).max())
    assert not np.array_equal(mine, p)  # it moved


def test_every_chain_noise_model_is_exactly_symmetric():
    """Every process noise the chains build is symmetric to the bit, as a covariance's
    rate must be (the propagation averages P + Q t with its transpose)."""
    from bench.settings.procedures import RotationAlignment, SelfCalibration
    from procedures.chain_filter import FilterModel

    for st, calibrate in ((SelfCalibration(bias_tau_s=600.0), True),
                          (SelfCalibration(bias_tau_s=600.0, base_velocity_sigma_mps=0.002,
                                           base_velocity_tau_s=5.0,
                                           base_velocity_period_s=8.0), True),
                          (RotationAlignment(bias_tau_s=300.0), False)):
        fm = FilterModel(st, 200.0, calibrate)
        for idx in (fm.first_idx, fm.fine_idx):
            q = fm.q[np.ix_(idx, idx)]
            assert np.array_equal(q, q.T)


def test_a_filters_loop_model_is_built_once_and_again_when_its_noise_changes():
    """The compiled loop's model (the filter's slice of Q and the shaping dynamics) is
    made once per filter, not per block, and made again when the base's sway changes
    them (set_base_attitude)."""
    from bench.settings.procedures import SelfCalibration
    from procedures.chain_filter import FilterModel

    sway = np.array([[0.0, 0.002, 0.001, 0.8], [0.001, 0.0, 0.0, 1.3]])  # vx vy vz, w
    fm = FilterModel(SelfCalibration(bias_tau_s=600.0, base_velocity_sigma_mps=0.002,
                                     base_velocity_tau_s=5.0, base_velocity_period_s=8.0),
                     200.0, True, sway)
    idx, consider = fm.first_idx, np.zeros(fm.first_idx.size, np.bool_)
    first = fm.loop_model(idx, consider, 5.0)
    assert fm.loop_model(idx, consider, 5.0) is first
    fm.set_base_attitude(dcm_from_euler(0.4, 0.0, 0.0))
    again = fm.loop_model(idx, consider, 5.0)
    assert again is not first
    assert np.array_equal(again.q, fm.q[np.ix_(idx, idx)])
    assert np.array_equal(again.f_ext, fm.f_ext[np.ix_(idx, idx)])
    assert not np.array_equal(again.q, first.q)


def test_the_shaping_states_estimate_follows_their_dynamics_to_second_order():
    """Between updates the shaping states' estimate (base velocity and displacement, the
    Gauss-Markov parts) moves as e + F_ext e t + F_ext (F_ext e t) t / 2, summed over the
    nonzeros of F_ext; the other estimates stay exactly as they are."""
    from bench.settings.procedures import SelfCalibration
    from procedures.chain_filter import FilterModel

    fm = FilterModel(SelfCalibration(bias_tau_s=600.0, base_velocity_sigma_mps=0.002,
                                     base_velocity_tau_s=5.0), 200.0, True)
    idx = fm.first_idx
    q, f_ext = fm.q[np.ix_(idx, idx)], np.ascontiguousarray(fm.f_ext[np.ix_(idx, idx)])
    assert np.count_nonzero(f_ext) > 0
    rng = np.random.default_rng(7)
    est = np.zeros(cl.N_EXT)
    est[idx] = rng.normal(size=idx.size) * SCALE[idx]
    s = np.zeros(10)
    s[0], s[7], s[9] = 1.0, 0.7, 50.0
    t_s = 0.02
    mine = est.copy()
    cl._propagate(fm.initial_p(idx), s, mine, np.zeros((3, 19)), t_s, 1.0, idx, SCALE, q,
                  f_ext, cl.nonzeros(f_ext))
    e = est[idx] / SCALE[idx]
    d1 = f_ext @ e * t_s
    want = est.copy()
    want[idx] += (d1 + 0.5 * (f_ext @ d1) * t_s) * SCALE[idx]
    moved = np.flatnonzero(f_ext.any(axis=1))
    assert moved.size and np.allclose(mine[idx], want[idx], rtol=1e-13, atol=0.0)
    still = np.setdiff1d(np.arange(idx.size), moved)
    assert np.array_equal(mine[idx[still]], est[idx[still]])


@pytest.mark.parametrize("size", [1e-4, 0.2])
def test_the_compensation_matrices_are_the_inverses_of_the_estimated_sensor_models(size):
    """comp = inv(I + dK + dM) of each triad, as LAPACK inverts the matrix built from
    the estimate's scale factor and misalignment slots."""
    rng = np.random.default_rng(7)
    est = rng.uniform(-size, size, cl.N_EXT)
    comp = np.empty(18)
    cl.update_compensation(est, comp)
    for at, sf, mis, pairs in ((0, cl.GYRO_SF_AT, cl.GYRO_MIS_AT, cl.GYRO_MIS_IJ),
                               (9, cl.ACCEL_SF_AT, cl.ACCEL_MIS_AT, cl.ACCEL_MIS_IJ)):
        m = np.eye(3) + np.diag(est[sf:sf + 3])
        for k, (i, j) in enumerate(pairs):
            m[i, j] += est[mis + k]
        np.testing.assert_allclose(comp[at:at + 9].reshape(3, 3), np.linalg.inv(m),
                                   rtol=0, atol=1e-15 * np.linalg.cond(m))

"""The simulated world against physics: closed-form increments, attitude consistency,
kinematic consistency on a disturbed base, noise statistics, determinism, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bench.errors import ConfigError
from bench.nav.attitude import DEG, dcm_from_euler, euler_from_dcm, rot_y, rotvec_to_dcm
from bench.nav.earth import EARTH_RATE_RAD_S, earth_rate_n, gravity, gravity_n, radii
from bench.nav.imu_errors import PAPER_ERRORS
from drivers.sim import _world_loop
from drivers.sim._world_loop import gravity_nb
from drivers.sim.scenario import SimSettings, load_scenario
from drivers.sim.world import World

LAT = 39.9 * DEG
ZERO_ERRORS = {"gyro_scale_factor_ppm": [0, 0, 0]}  # replaces the scenario's errors: all 0


def world(scenario: str = "paper", errors: dict | None = ZERO_ERRORS, **sim) -> World:
    cfg = {"sim": {"scenario": scenario, **sim}}
    if errors is not None:
        cfg["sim"]["imu_errors"] = errors
    return World(SimSettings.from_config(cfg))


def test_static_increments_are_earth_rate_and_gravity():
    w = world()
    s = w.step(50)
    dt = 1 / 200
    c_bn = dcm_from_euler(1.0 * DEG, 0.5 * DEG, 0.2 * DEG)  # gimbal at 0: C_r^n = C_b^n
    np.testing.assert_allclose(s.c_rn[-1], c_bn, atol=1e-15)
    expect_w = c_bn.T @ earth_rate_n(LAT) * dt
    expect_f = -c_bn.T @ gravity_n(LAT, 50.0) * dt
    assert np.max(np.abs(s.true_dtheta_rad - expect_w)) < 1e-18
    assert np.max(np.abs(s.true_dv_mps - expect_f)) < 1e-15
    np.testing.assert_array_equal(s.dtheta_rad, s.true_dtheta_rad)  # no errors, no noise


def test_paper_scenario_applies_the_error_model():
    w = World(SimSettings.from_config({}))
    assert w.settings.scenario == "paper" and w.settings.rate_hz == 200
    s = w.step(20)
    g, a = PAPER_ERRORS.apply(s.true_dtheta_rad, s.true_dv_mps, 1 / 200)
    np.testing.assert_allclose(s.dtheta_rad, g, rtol=0, atol=1e-18)
    np.testing.assert_allclose(s.dv_mps, a, rtol=0, atol=1e-16)


def _closed_form_y(theta1, theta2, omega, v):
    """Integral of R_y(theta)^T v dt for theta = theta1 + omega (t - t1)."""
    ic = (math.sin(theta2) - math.sin(theta1)) / omega  # int cos
    is_ = (math.cos(theta1) - math.cos(theta2)) / omega  # int sin
    return np.array([ic * v[0] - is_ * v[2], v[1] * (theta2 - theta1) / omega,
                     is_ * v[0] + ic * v[2]])


def test_constant_rate_inner_rotation_closed_form():
    w = world()
    w.set_mode(1, "Rate")
    t_ramp = w.set_rate(1, 30.0)  # 30 deg/s at the default 30 deg/s^2: 1 s ramp
    assert t_ramp == pytest.approx(1.0)
    s = w.step(2000)
    c_bn = dcm_from_euler(1.0 * DEG, 0.5 * DEG, 0.2 * DEG)
    wie_b = c_bn.T @ earth_rate_n(LAT)
    f_b = -c_bn.T @ gravity_n(LAT, 50.0)
    omega = 30.0 * DEG
    worst_w = worst_f = 0.0
    for k in range(400, 2000, 37):  # after the ramp: theta = 15 deg + omega (t - 1)
        t1, t2 = k / 200, (k + 1) / 200
        th1, th2 = 15 * DEG + omega * (t1 - 1), 15 * DEG + omega * (t2 - 1)
        dth = _closed_form_y(th1, th2, omega, wie_b) + np.array([0, omega * (t2 - t1), 0])
        dv = _closed_form_y(th1, th2, omega, f_b)
        worst_w = max(worst_w, np.max(np.abs(s.true_dtheta_rad[k] - dth)))
        worst_f = max(worst_f, np.max(np.abs(s.true_dv_mps[k] - dv)))
    assert worst_w < 1e-12
    assert worst_f < 1e-12
    assert s.inner_deg[-1] == pytest.approx(15 + 30 * 9, abs=1e-9)


def _rate_integrand_check(w: World, samples, ks, accel_deg_s2, rate_deg_s) -> None:
    """Independent reference: high-order quadrature of R_y(theta(t))^T (C_n^b w_ie) +
    theta_dot e_y, with theta(t) from the ramp kinematics written out here."""
    c_bn = dcm_from_euler(1.0 * DEG, 0.5 * DEG, 0.2 * DEG)
    wie_b = c_bn.T @ earth_rate_n(LAT)
    t_ramp = rate_deg_s / accel_deg_s2

    def theta(t):
        if t < t_ramp:
            return 0.5 * accel_deg_s2 * t * t * DEG, accel_deg_s2 * t * DEG
        return (0.5 * accel_deg_s2 * t_ramp**2 + rate_deg_s * (t - t_ramp)) * DEG, \
            rate_deg_s * DEG

    x, wts = np.polynomial.legendre.leggauss(24)

    def integral(a, b):  # 24-point Gauss-Legendre on one smooth piece
        ts = 0.5 * (a + b) + 0.5 * (b - a) * x
        vals = np.array([rot_y(theta(t)[0]).T @ wie_b + np.array([0, theta(t)[1], 0])
                         for t in ts])
        return 0.5 * (b - a) * (wts @ vals)

    hit = False
    for k in ks:
        t1, t2 = k / 200, (k + 1) / 200
        if t1 < t_ramp < t2:  # the profile breakpoint splits the slot
            ref = integral(t1, t_ramp) + integral(t_ramp, t2)
            hit = True
        else:
            ref = integral(t1, t2)
        assert np.max(np.abs(samples.true_dtheta_rad[k] - ref)) < 1e-12, k
    assert hit
    # without the split, quadrature over the kink is visibly worse: the split matters
    k = int(t_ramp * 200)
    assert np.max(np.abs(samples.true_dtheta_rad[k] - integral(k / 200, (k + 1) / 200))) > 1e-12


def test_ramp_with_breakpoint_inside_a_slot_matches_quadrature():
    w = world()
    w.set_mode(1, "Rate")
    w.set_limits(1, 30.0, 7.0)
    w.set_rate(1, 29.0)  # ramp ends at 29/7 s = 4.142857 s, inside slot 828
    s = w.step(900)
    _rate_integrand_check(w, s, [0, 1, 400, 827, 828, 829, 899], 7.0, 29.0)


def _c_r_inertial(c_rn: np.ndarray, t: float) -> np.ndarray:
    """C_r^{n0}: attitude relative to the inertial frame aligned with n at t = 0."""
    u = earth_rate_n(LAT) / EARTH_RATE_RAD_S
    return rotvec_to_dcm(u * EARTH_RATE_RAD_S * t) @ c_rn


def test_attitude_truth_consistent_with_increments_two_axes_turning():
    w = World(SimSettings.from_config({"sim": {"scenario": "paper", "imu_errors": ZERO_ERRORS},
                                       "table": {"max_rate_deg_s": 100,
                                                 "max_accel_deg_s2": 50}}))
    w.set_mode(1, "Rate")
    w.set_mode(2, "Rate")
    w.set_rate(1, 60.0)
    w.set_rate(2, 40.0)
    s = w.step(1000)
    worst = 0.0
    for k in range(1, 999, 7):
        a = _c_r_inertial(s.c_rn[k - 1], s.time_s[k - 1])
        b = _c_r_inertial(s.c_rn[k], s.time_s[k])
        rel = a.T @ b  # rotation of r over slot k
        phi = np.array([rel[2, 1] - rel[1, 2], rel[0, 2] - rel[2, 0], rel[1, 0] - rel[0, 1]])
        angle = math.asin(min(1.0, np.linalg.norm(phi) / 2))
        phi = phi / np.linalg.norm(phi) * angle
        d0, d1 = s.true_dtheta_rad[k - 1], s.true_dtheta_rad[k]
        coned = d1 + np.cross(d0, d1) / 12.0
        worst = max(worst, np.max(np.abs(phi - coned)))
    assert worst < 2e-10


def test_disturbed_velocity_and_specific_force_are_consistent():
    """At 1000 Hz on the disturbed base: vel_n is the derivative of the position (from
    lat/lon/height), and C_r^n dv + g dt - Coriolis dt is the velocity change."""
    w = World(SimSettings.from_config({"sim": {"scenario": "disturbed",
                                               "imu_errors": ZERO_ERRORS,
                                               "noise": {"gyro_arw_deg_rt_h": 0,
                                                         "accel_white_ug_rt_hz": 0,
                                                         "gyro_bias_instability_deg_h": 0,
                                                         "accel_bias_instability_ug": 0}},
                                       "imu": {"rate_hz": 1000}}))
    s = w.step(3000)
    rm, rn = radii(LAT)
    pos = np.column_stack([s.lat_rad * (rm + 50.0), s.height_m,
                           s.lon_rad * (rn + 50.0) * math.cos(LAT)])
    dt = 1e-3
    d1 = (pos[3:-1] - pos[1:-3]) / (2 * dt)
    d2 = (pos[4:] - pos[:-4]) / (4 * dt)
    v_fd = (4 * d1 - d2) / 3  # Richardson: truncation error O(dt^4)
    assert np.max(np.abs(s.vel_n).max()) > 5e-4  # the base really moves
    err = np.abs(v_fd - s.vel_n[2:-2]).max(axis=0)
    # up: finite-difference truncation only; north/east also see the float resolution of
    # lat/lon (~1e-9 m over 2 ms)
    assert err[1] < 3e-8 and err[0] < 1e-5 and err[2] < 1e-5, err
    wie = earth_rate_n(LAT)
    worst = 0.0
    for k in range(1, 2999, 3):
        c = s.c_rn[k - 1]
        dv_n = c @ (s.true_dv_mps[k] + 0.5 * np.cross(s.true_dtheta_rad[k], s.true_dv_mps[k]))
        v_mid = 0.5 * (s.vel_n[k - 1] + s.vel_n[k])
        g = gravity(s.lat_rad[k], s.height_m[k])
        pred = dv_n + np.array([0, -g, 0]) * dt - np.cross(2 * wie, v_mid) * dt
        worst = max(worst, np.max(np.abs(pred - (s.vel_n[k] - s.vel_n[k - 1]))))
    assert worst < 1e-8


def test_gravity_kernel_matches_earth_module():
    for lat_deg, h in ((0.0, 0.0), (39.9, 50.0), (-75.0, 3000.0), (90.0, -20.0)):
        assert gravity_nb(lat_deg * DEG, h) == pytest.approx(gravity(lat_deg * DEG, h),
                                                             rel=1e-15)


def test_chunking_and_seed_determinism():
    def run(chunks, seed=3):
        w = world("disturbed", errors=None, seed=seed)
        out = []
        for i, n in enumerate(chunks):
            if i == 1:
                w.move_by(1, 90.0)
                w.set_mode(2, "Rate")
                w.set_rate(2, -10.0)
            out.append(w.step(n))
        return out

    a = run([400, 600])
    b = run([400, 1, 298, 301])
    for key in ("dtheta_rad", "dv_mps", "true_dtheta_rad", "c_rn", "vel_n", "inner_deg"):
        xa = np.concatenate([getattr(x, key) for x in a])
        xb = np.concatenate([getattr(x, key) for x in b])
        assert np.array_equal(xa, xb), key
    c = run([400, 600], seed=4)
    assert not np.array_equal(a[1].dtheta_rad, c[1].dtheta_rad)


def test_a_still_dwell_gives_the_same_bytes_slot_by_slot_as_in_one_step():
    """On a still base with both gimbals resting, the kernel reuses one node's motion for
    the next nodes and slots of that pair of resting segments; a call of one slot
    evaluates every node. Both give the same bytes over a dwell, a move of the outer
    axis (0 to 30 deg: 1 s at 30 deg/s^2 each way) and the dwell after it, in one call."""
    w = world("paper")
    rest_i = np.array([[0.0, 10.0, 0.0, 0.0, 10.0]])
    move_o = np.array([[0.0, 0.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 30.0, 0.0],
                       [2.0, 15.0, 30.0, -30.0, 15.0], [3.0, 30.0, 0.0, 0.0, 30.0]])
    n = int(4.0 * w.rate_hz)

    def outputs(m: int) -> _world_loop.Outputs:
        return _world_loop.Outputs(np.empty((m, 3)), np.empty((m, 3)), np.empty((m, 3)),
                                   np.empty((m, 3)), np.empty((m, 3, 3)), np.empty((8, m)))

    def run(k0: int, m: int) -> _world_loop.Outputs:
        out = outputs(m)
        _world_loop.run_world(k0, m, w.rate_hz, w._quad, rest_i, move_o, w._base, w._sensor,
                              np.zeros((0, 12)), out, w._work)
        return out

    one_call = run(0, n)
    by_slot = [run(k, 1) for k in range(n)]
    for f in _world_loop.Outputs._fields:
        joined = np.concatenate([getattr(o, f) for o in by_slot], axis=1 if f == "state" else 0)
        assert np.array_equal(getattr(one_call, f), joined), f
    assert one_call.state[1, -1] == 30.0 and one_call.state[1, 0] == 0.0


def test_white_noise_statistics():
    w = world("realistic", errors=ZERO_ERRORS,
              noise={"gyro_bias_instability_deg_h": 0.0, "accel_bias_instability_ug": 0.0})
    s = w.step(60000)
    dt = 1 / 200
    e_g = s.dtheta_rad - s.true_dtheta_rad
    e_a = s.dv_mps - s.true_dv_mps
    arw = 0.0005 * DEG / 60.0  # rad/sqrt(s)
    vrw = 10 * 9.80665e-6     # m/s/sqrt(s)
    np.testing.assert_allclose(e_g.std(axis=0), arw * math.sqrt(dt), rtol=0.02)
    np.testing.assert_allclose(e_a.std(axis=0), vrw * math.sqrt(dt), rtol=0.02)
    # angle random walk: the summed error after T grows as arw * sqrt(T)
    T = 10.0
    sums = e_g[: 6000 * 10].reshape(-1, int(T * 200), 3).sum(axis=1)
    np.testing.assert_allclose(np.sqrt((sums**2).mean()), arw * math.sqrt(T), rtol=0.2)


def test_gauss_markov_bias_statistics():
    w = world("realistic", errors=ZERO_ERRORS,
              noise={"gyro_arw_deg_rt_h": 0.0, "accel_white_ug_rt_hz": 0.0,
                     "gyro_bias_instability_deg_h": 0.003, "accel_bias_instability_ug": 5.0,
                     "bias_tau_s": 0.5})
    s = w.step(80000)  # 400 s = 800 correlation times
    dt = 1 / 200
    b_g = (s.dtheta_rad - s.true_dtheta_rad) / dt
    b_a = (s.dv_mps - s.true_dv_mps) / dt
    np.testing.assert_allclose(b_g.std(axis=0), 0.003 * DEG / 3600, rtol=0.1)
    np.testing.assert_allclose(b_a.std(axis=0), 5 * 9.80665e-6, rtol=0.1)
    lag = 100  # 0.5 s = tau: autocorrelation exp(-1)
    x = b_a - b_a.mean(axis=0)
    rho = (x[:-lag] * x[lag:]).mean(axis=0) / x.var(axis=0)
    np.testing.assert_allclose(rho, math.exp(-1), atol=0.08)


def test_quantisation_carries_the_remainder():
    q = 2.0 ** -21 * DEG
    w = world(noise={"gyro_quantum_rad": q, "accel_quantum_mps": 2.0 ** -22})
    s = w.step(4000)
    steps = s.dtheta_rad / q
    assert np.max(np.abs(steps - np.round(steps))) < 1e-6
    # no drift from rounding: the sum differs from the true sum by less than one quantum
    assert np.all(np.abs(s.dtheta_rad.sum(0) - s.true_dtheta_rad.sum(0)) <= q)
    assert np.all(np.abs(s.dv_mps.sum(0) - s.true_dv_mps.sum(0)) <= 2.0 ** -22)


@pytest.mark.parametrize("cfg, words", [
    ({"site": {"latitude_deg": 91.0}}, ["site.latitude_deg", "-89.9 to 89.9"]),
    ({"imu": {"rate_hz": 50}}, ["imu.rate_hz", "100 to 1000"]),
    ({"sim": {"scenario": "stormy"}}, ["stormy", "paper"]),
    ({"sim": {"noise": {"gyro_arw_deg_rt_h": -1}}}, ["sim.noise.gyro_arw_deg_rt_h", "0 to"]),
    ({"sim": {"noise": {"arw": 1}}}, ["sim.noise.arw", "gyro_arw_deg_rt_h"]),
    ({"table": {"max_rate_deg_s": -3}}, ["table.max_rate_deg_s", "0.001 to"]),
    ({"sim": {"disturbance": {"sway_period_s": {"roll": 0}}}},
     ["sway_period_s.roll", "more than 0"]),
    ({"sim": {"seed": -1}}, ["sim.seed"]),
    ({"table": {"inner_travel_deg": [10, -10]}}, ["table.inner_travel_deg", "lo < hi"]),
])
def test_bad_input_names_the_key(cfg, words):
    """The settings schema checks what the simulator is given (bench/settings)."""
    with pytest.raises(ConfigError) as e:
        SimSettings.from_config(cfg)
    for word in words:
        assert word in str(e.value)


def test_scenarios_as_specified():
    for name in ("paper", "realistic", "disturbed"):
        s = SimSettings.from_config({"sim": {"scenario": name}})
        assert (s.latitude_deg, s.longitude_deg, s.height_m, s.rate_hz) == (39.9, 116.4, 50, 200)
        assert (s.heading_deg, s.pitch_deg, s.roll_deg) == (1.0, 0.5, 0.2)
        assert s.errors.to_dict() == PAPER_ERRORS.to_dict()
    assert not SimSettings.from_config({}).has_noise
    d = SimSettings.from_config({"sim": {"scenario": "disturbed"}})
    assert d.gyro_arw_deg_rt_h == 0.0005 and d.accel_white_ug_rt_hz == 10
    assert list(d.sway_amplitude_deg) == [0.3, 0.2, 0.1]
    assert list(d.sway_period_s) == [7, 9, 12]
    assert np.linalg.norm(d.lever_arm_m) == pytest.approx(0.3)
    assert load_scenario("realistic")["sim"]["noise"]["gyro_bias_instability_deg_h"] == 0.003


def test_disturbed_sway_amplitudes_in_truth():
    w = world("disturbed", errors=None)
    s = w.step(200 * 36)  # 36 s: whole periods of 9 and 12 s, ~5 of 7 s
    eul = np.array([euler_from_dcm(c) for c in s.c_rn[::10]]) / DEG
    half_range = (eul.max(0) - eul.min(0)) / 2
    np.testing.assert_allclose(half_range, [0.1, 0.2, 0.3], rtol=0.02)  # heading, pitch, roll
    rms = np.sqrt((s.vel_n ** 2).sum(1).mean())
    assert 1e-3 < rms < 3e-3  # 1 mm/s vibration plus 0.3 m lever arm on the sway


@pytest.mark.parametrize("scenario, tol_rad, tol_mps", [("paper", 1e-16, 1e-15),
                                                         ("disturbed", 1e-15, 1e-12)])
def test_scenario_quadrature_has_converged(scenario, tol_rad, tol_mps):
    """The scenario's node count against 8 nodes, with both axes moving and breakpoints."""
    def run(nodes=None):
        sim = {"scenario": scenario, "imu_errors": ZERO_ERRORS}
        if nodes:
            sim["quadrature_nodes"] = nodes
        w = World(SimSettings.from_config({"sim": sim, "table": {"max_rate_deg_s": 100,
                                                                 "max_accel_deg_s2": 50}}))
        w.set_mode(1, "Rate")
        w.set_rate(1, 90.0)
        w.move_by(2, 200.0)
        return w.step(1500)

    a, b = run(), run(8)
    assert np.max(np.abs(a.true_dtheta_rad - b.true_dtheta_rad)) < tol_rad
    assert np.max(np.abs(a.true_dv_mps - b.true_dv_mps)) < tol_mps


def test_table_travel_from_config():
    s = SimSettings.from_config({"table": {"outer_travel_deg": [-95, 95],
                                           "inner_travel_deg": []}})
    w = World(s)
    assert w.limits(2).travel_deg == (-95.0, 95.0) and w.limits(1).travel_deg is None
    from drivers.errors import LimitExceeded
    with pytest.raises(LimitExceeded, match="travel"):
        w.move_to(2, 120.0)
    w.move_to(1, 720.0)


def test_the_bias_instability_state_kept_at_a_time_is_the_one_the_samples_carry():
    # white noise off: a sample's error is the Gauss-Markov bias it carries, so the state
    # kept at 1 s must be the error of the sample that starts there
    noise = {"gyro_arw_deg_rt_h": 0.0, "accel_white_ug_rt_hz": 0.0}
    w = world("realistic", errors=ZERO_ERRORS, noise=noise, seed=7)
    w.keep_bias_at([1.0])
    s = w.step(1000)  # one call across the kept time: split inside it
    drift_deg_h, bias_ug = w.bias_instability_at(1.0)
    dt, k = 1 / 200, 200
    np.testing.assert_allclose((s.dv_mps[k] - s.true_dv_mps[k]) / dt / 9.80665e-6, bias_ug,
                               rtol=1e-6)
    np.testing.assert_allclose((s.dtheta_rad[k] - s.true_dtheta_rad[k]) / dt / (DEG / 3600),
                               drift_deg_h, rtol=1e-6)
    assert np.max(np.abs(bias_ug)) > 0.5  # a state of 5 ug rms, not zero
    assert w.bias_instability_at(2.0) is None  # not asked for
    plain = world("realistic", errors=ZERO_ERRORS, noise=noise, seed=7).step(1000)
    assert np.array_equal(plain.dv_mps, s.dv_mps) and np.array_equal(plain.c_rn, s.c_rn)

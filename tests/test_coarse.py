"""i0 coarse alignment: closed forms against quadrature, and alignment on the World."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bench.nav import _coarse_loop
from bench.nav.attitude import dcm_to_rotvec, quat_to_dcm, rot_y, rotvec_to_dcm, skew
from bench.nav.coarse import (
    coarse_align,
    earth_rotation_i0_n,
    gravity_integral_i0,
    vector_marks,
    wahba,
)
from bench.nav.earth import EARTH_RATE_RAD_S, earth_rate_n, gravity
from bench.path import Path
from bench.simulate import resolved_cfg, run_path
from procedures import self_calibration as sc

LAT = math.radians(39.9)


def test_earth_rotation_is_a_turn_about_the_earth_axis():
    t = 3600.0 * 6  # a quarter day: 90 deg about the Earth axis
    c = earth_rotation_i0_n(t, LAT)
    axis = np.array([math.cos(LAT), math.sin(LAT), 0.0])
    rv = dcm_to_rotvec(c)
    assert np.allclose(rv, axis * EARTH_RATE_RAD_S * t, atol=1e-12)


def test_gravity_integral_matches_quadrature():
    t = 500.0
    taus = np.linspace(0.0, t, 20001)
    g = np.array([0.0, gravity(LAT, 50.0), 0.0])
    vals = np.array([earth_rotation_i0_n(tau, LAT) @ g for tau in taus])
    quad = np.trapezoid(vals, taus, axis=0)
    assert np.allclose(gravity_integral_i0(t, LAT, 50.0), quad, rtol=0, atol=1e-6)


def test_wahba_recovers_a_rotation():
    rng = np.random.default_rng(3)
    c = rotvec_to_dcm(np.array([0.3, -1.2, 0.7]))
    obs = rng.normal(size=(6, 3))
    assert np.allclose(wahba(obs @ c.T, obs), c, atol=1e-12)
    assert np.allclose(rot_y(0.1) @ rot_y(-0.1), np.eye(3))


def _angle_deg(c_est, c_true):
    return math.degrees(float(np.linalg.norm(dcm_to_rotvec(c_est @ c_true.T))))


def test_coarse_exact_on_error_free_turning_imu():
    zero = {"accel_bias_ug": [0, 0, 0], "accel_scale_factor_ppm": [0, 0, 0],
            "accel_misalignment_arcsec": {"yx": 0, "zx": 0, "zy": 0},
            "gyro_drift_deg_h": [0, 0, 0], "gyro_scale_factor_ppm": [0, 0, 0],
            "gyro_misalignment_arcsec": {k: 0 for k in ("xy", "xz", "yx", "yz", "zx", "zy")}}
    cfg = resolved_cfg("paper", sim={"imu_errors": zero, "attitude": {"heading_deg": 123.0}})
    batch, _, c_rn = run_path(cfg, sc.build_path(cfg))
    n = 150 * 200  # mid-path, the IMU has turned about both axes
    r = coarse_align(batch.dtheta_rad[:n], batch.dv_mps[:n], 200.0, LAT, 50.0)
    assert _angle_deg(r.c_rn, c_rn[n - 1]) < 1e-3  # 3.6": algorithm and quadrature only


def test_coarse_on_disturbed_base_within_a_degree():
    cfg = resolved_cfg("disturbed", sim={"attitude": {"heading_deg": 300.0}, "seed": 4})
    batch, _, c_rn = run_path(cfg, sc.build_path(cfg))
    n = 300 * 200
    r = coarse_align(batch.dtheta_rad[:n], batch.dv_mps[:n], 200.0, LAT, 50.0)
    assert _angle_deg(r.c_rn, c_rn[n - 1]) < 1.0


# ---- the coarse heading error on the self-calibration path (0.43 deg on "paper") ----
T_S = 305.0  # the chain's coarse_s
ZERO_ERRORS = {"accel_bias_ug": [0, 0, 0], "accel_scale_factor_ppm": [0, 0, 0],
               "accel_misalignment_arcsec": {"yx": 0, "zx": 0, "zy": 0},
               "gyro_drift_deg_h": [0, 0, 0], "gyro_scale_factor_ppm": [0, 0, 0],
               "gyro_misalignment_arcsec": {k: 0 for k in ("xy", "xz", "yx", "yz", "zx", "zy")}}


def _coarse_window(cfg):
    """The World's samples and true C_r^n over the first T_S s of the 615 s path."""
    full = sc.build_path(cfg)
    path = Path(full.name, T_S + 1.0, [s for s in full.steps if s.at_s < T_S])
    batch, world, c_rn = run_path(cfg, path)
    n = int(round(T_S * 200))
    return batch.dtheta_rad[:n], batch.dv_mps[:n], world, c_rn[:n]


def _error_n(c_est, c_true):
    """Rotation vector of c_est against c_true, n axes (N, U, E), rad."""
    return dcm_to_rotvec(c_est @ c_true.T)


def test_coarse_exact_over_the_calibration_turns_once_the_sensor_errors_are_removed():
    # the whole 305 s window of turns: with the World's own errors compensated the i0
    # alignment is exact, so the 0.43 deg of the paper scenario is the sensor errors
    # (no time offset, sign or rotation assumption in the algorithm)
    th, dv, world, c_rn = _coarse_window(resolved_cfg("paper"))
    raw = coarse_align(th, dv, 200.0, LAT, 50.0)
    assert abs(math.degrees(_error_n(raw.c_rn, c_rn[-1])[1])) > 0.3
    th_c, dv_c = world.settings.errors.compensate(th, dv, 1.0 / 200.0)
    fixed = coarse_align(th_c, dv_c, 200.0, LAT, 50.0)
    assert _angle_deg(fixed.c_rn, c_rn[-1]) < 1e-3


@pytest.mark.parametrize("heading_deg", [1.0, 90.0])
def test_coarse_heading_error_is_the_gyro_errors_on_the_turns_read_as_earth_rate(heading_deg):
    """First-order prediction of the coarse error from the gyro attitude error alone.

    With only the gyro scale factors and misalignments wrong, the gyro attitude is
    C' = (I - [psi x]) C with C = C_r^r0 from the World's truth, so the specific-force
    integral is off by du(t) = -int psi x f_r0 dt (f_r0: gravity, static base). Matching
    ref_j = C_r0^i0 u_j to first order gives [ref_j x] theta = C_r0^i0 du_j (least
    squares over the vector times), and C_r^n at t_s is off by theta - C_r0^i0 psi(t_s)
    in i0 axes. The measured error must be that, and about 0.3 deg of heading.
    """
    gyro = resolved_cfg("paper")["sim"]["imu_errors"]
    errs = {**ZERO_ERRORS, "gyro_scale_factor_ppm": gyro["gyro_scale_factor_ppm"],
            "gyro_misalignment_arcsec": gyro["gyro_misalignment_arcsec"]}
    cfg = resolved_cfg("paper", sim={"imu_errors": errs, "attitude": {"heading_deg": heading_deg}})
    th, dv, _, c_rn = _coarse_window(cfg)
    n, dt = th.shape[0], 1.0 / 200.0
    r = coarse_align(th, dv, 200.0, LAT, 50.0)
    measured = _error_n(r.c_rn, c_rn[-1])
    # psi(t) at every sample: the gyro-only attitude against truth (r0 axes)
    q, u = np.zeros((n, 4)), np.zeros((n, 3))
    _coarse_loop.coarse_loop(np.ascontiguousarray(th), np.ascontiguousarray(dv),
                            np.arange(1, n + 1), q, u)
    t = np.arange(1, n + 1) * dt
    w = earth_rate_n(LAT) / EARTH_RATE_RAD_S
    k = skew(w)
    a = EARTH_RATE_RAD_S * t
    c_n_i0 = (np.eye(3) + np.sin(a)[:, None, None] * k
              + (1.0 - np.cos(a))[:, None, None] * (k @ k))
    c0 = c_rn[0]  # C_r0^i0: the IMU rests for the first 10 s and n at t=0 is i0
    c_true = np.einsum("ji,njk,nkl->nil", c0, c_n_i0, c_rn)
    e = np.einsum("nij,nkj->nik", quat_to_dcm(q), c_true)  # I - [psi x]
    psi = 0.5 * np.stack([e[:, 1, 2] - e[:, 2, 1], e[:, 2, 0] - e[:, 0, 2],
                          e[:, 0, 1] - e[:, 1, 0]], -1)
    f_r0 = np.einsum("ji,njk,k->ni", c0, c_n_i0, np.array([0.0, gravity(LAT, 50.0), 0.0]))
    du = -np.cumsum(np.cross(psi, f_r0), axis=0) * dt
    marks = vector_marks(n)
    ref = np.array([gravity_integral_i0(m * dt, LAT, 50.0) for m in marks])
    theta = np.linalg.lstsq(np.vstack([skew(x) for x in ref]),
                            np.concatenate([c0 @ du[m - 1] for m in marks]), rcond=None)[0]
    predicted = c_n_i0[-1].T @ (theta - c0 @ psi[-1])
    assert np.linalg.norm(measured - predicted) < 0.03 * np.linalg.norm(measured), \
        (np.degrees(measured), np.degrees(predicted))
    assert abs(math.degrees(measured[1])) > 0.2  # the heading: tenths of a degree

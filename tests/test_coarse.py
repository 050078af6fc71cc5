"""i0 coarse alignment: closed forms against quadrature, and alignment on the World."""

from __future__ import annotations

import math

import numpy as np
from chain_sim import resolved_cfg, run_path

from bench.nav.attitude import dcm_to_rotvec, rot_y, rotvec_to_dcm
from bench.nav.coarse import coarse_align, earth_rotation_i0_n, gravity_integral_i0, wahba
from bench.nav.earth import EARTH_RATE_RAD_S, gravity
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

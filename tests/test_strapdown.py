"""Strapdown API: inputs, recording, compiled Earth model, reverse navigation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _motion import GimbalMotion, gimbal_increments, static_increments, true_c_rn

from bench.nav import _loop, earth
from bench.nav.attitude import ARCSEC, DEG, attitude_error, dcm_from_euler
from bench.nav.strapdown import NavState, navigate

LAT = 39.9 * DEG
H = 50.0
RATE = 200.0


def _state(c=None, lat=LAT):
    return NavState.at_rest(np.eye(3) if c is None else c, lat, 116.4 * DEG, H)


def test_compiled_gravity_and_radii_match_earth_module():
    for lat_deg in np.linspace(-90.0, 90.0, 37):
        for h in (-400.0, 0.0, 50.0, 8848.0):
            lat = math.radians(lat_deg)
            g_py = earth.gravity(lat, h)
            assert abs(_loop.gravity_nb(lat, h) - g_py) <= 1e-15 * g_py
            rm, rn = earth.radii(lat)
            rm2, rn2 = _loop.radii_nb(lat)
            assert abs(rm2 - rm) <= 1e-15 * rm and abs(rn2 - rn) <= 1e-15 * rn
    assert _loop.EARTH_RATE_RAD_S == earth.EARTH_RATE_RAD_S
    assert _loop.ECC2 == earth.ECC2


@pytest.mark.parametrize("lat_deg", [90.5, -91.0, float("nan")])
def test_bad_latitude_names_parameter_and_range(lat_deg):
    dth, dv = np.zeros((2, 3)), np.zeros((2, 3))
    with pytest.raises(ValueError, match=r"latitude.*\[-90, 90\]"):
        navigate(_state(lat=math.radians(lat_deg)), dth, dv, RATE)


@pytest.mark.parametrize("rate", [0.0, -200.0, float("inf")])
def test_bad_rate_names_parameter(rate):
    with pytest.raises(ValueError, match=r"rate_hz.*> 0"):
        navigate(_state(), np.zeros((2, 3)), np.zeros((2, 3)), rate)


def test_bad_arrays_are_refused():
    with pytest.raises(ValueError, match=r"dtheta_rad must be an \(n, 3\)"):
        navigate(_state(), np.zeros((2, 4)), np.zeros((2, 3)), RATE)
    bad = np.zeros((2, 3))
    bad[1, 2] = np.nan
    with pytest.raises(ValueError, match="dv_mps must be finite"):
        navigate(_state(), np.zeros((2, 3)), bad, RATE)
    with pytest.raises(ValueError, match="differ in shape"):
        navigate(_state(), np.zeros((2, 3)), np.zeros((3, 3)), RATE)
    with pytest.raises(ValueError, match="record_every"):
        navigate(_state(), np.zeros((2, 3)), np.zeros((2, 3)), RATE, record_every=0)
    with pytest.raises(ValueError, match="c_rn must be a rotation"):
        navigate(_state(c=2 * np.eye(3)), np.zeros((2, 3)), np.zeros((2, 3)), RATE)


def test_recording_indices_forward_and_reverse():
    c = dcm_from_euler(0.3, 0.01, -0.02)
    dth, dv = static_increments(c, LAT, H, 1005, RATE)
    final, tr = navigate(_state(c), dth, dv, RATE, record_every=100)
    assert tr.index.tolist() == [0] + list(range(100, 1001, 100)) + [1005]
    np.testing.assert_allclose(tr.time_s[-1], 1005 / RATE)
    np.testing.assert_array_equal(tr.vel_n[-1], final.vel_n)
    back, trr = navigate(final, dth, dv, RATE, reverse=True, record_every=100)
    assert trr.index.tolist() == list(range(0, 1001, 100)) + [1005]
    np.testing.assert_array_equal(trr.vel_n[0], back.vel_n)


def test_reverse_over_stored_300s_rotating_segment_returns_initial_attitude():
    """Both axes turning; start reverse from the true end state, arrive at the true start."""
    motion = GimbalMotion([(300.0, 60 * DEG, 40 * DEG)], inner0_rad=0.2, outer0_rad=-0.1)
    c_bn = dcm_from_euler(1 * DEG, 0.5 * DEG, 0.2 * DEG)
    n = int(300 * RATE)
    dth, dv = gimbal_increments(motion, c_bn, LAT, H, n, RATE)
    end = NavState.at_rest(true_c_rn(motion, c_bn, n / RATE), LAT, 116.4 * DEG, H)
    start, tr = navigate(end, dth, dv, RATE, reverse=True, record_every=200)
    err = attitude_error(start.c_rn, true_c_rn(motion, c_bn, 0.0)) / ARCSEC
    assert np.max(np.abs(err)) < 0.01
    assert np.max(np.abs(tr.vel_n)) < 1e-3
    assert tr.index[0] == 0 and tr.index[-1] == n


def test_reverse_undoes_forward_with_moving_state():
    """Forward from a moving state, then reverse from its end: back to the start."""
    c = dcm_from_euler(0.7, 0.02, 0.01)
    dth, dv = static_increments(c, LAT, H, 20000, RATE)
    dth = dth + 1e-5 * np.sin(np.arange(20000) / 50.0)[:, None]
    st = NavState(c, np.array([3.0, 0.0, -2.0]), LAT, 1.0, H)
    end, _ = navigate(st, dth, dv, RATE)
    back, _ = navigate(end, dth, dv, RATE, reverse=True)
    assert np.max(np.abs(attitude_error(back.c_rn, c))) / ARCSEC < 1e-3
    np.testing.assert_allclose(back.vel_n, st.vel_n, atol=1e-6)
    assert abs(back.lat_rad - LAT) * earth.SEMI_MAJOR_M < 1e-3
    assert abs(back.lon_rad - 1.0) * earth.SEMI_MAJOR_M < 1e-3

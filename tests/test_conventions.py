"""Hand-checked DCMs from heading/pitch/roll in N-U-E with body x fwd, y up, z right."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bench.nav.attitude import (
    DEG,
    dcm_from_euler,
    euler_from_dcm,
    gimbal_dcm,
    heading_rad,
    quat_to_dcm,
    rot_x,
    rot_y,
)

# columns of C_b^n are the body axes x (fwd), y (up), z (right) written in (N, U, E)


def test_zero_attitude_is_identity():
    np.testing.assert_allclose(dcm_from_euler(0, 0, 0), np.eye(3), atol=1e-15)


def test_heading_east():
    # heading 90 deg: nose east, up stays up, right wing points south
    expect = np.array([[0, 0, -1], [0, 1, 0], [1, 0, 0]], float)
    np.testing.assert_allclose(dcm_from_euler(90 * DEG, 0, 0), expect, atol=1e-15)


def test_pitch_up_30():
    # nose up 30 deg: x = (cos30, sin30, 0); body up tilts back to north-negative
    c, s = math.cos(30 * DEG), math.sin(30 * DEG)
    expect = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    np.testing.assert_allclose(dcm_from_euler(0, 30 * DEG, 0), expect, atol=1e-15)


def test_roll_right_wing_down_20():
    # right wing (z) dips: z = (0, -sin20, cos20); body up leans east: y = (0, cos, sin)
    c, s = math.cos(20 * DEG), math.sin(20 * DEG)
    expect = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    np.testing.assert_allclose(dcm_from_euler(0, 0, 20 * DEG), expect, atol=1e-15)


def test_heading_east_then_pitch_up():
    # heading 90, pitch 45: nose points east and up
    c = dcm_from_euler(90 * DEG, 45 * DEG, 0)
    r = math.sqrt(0.5)
    np.testing.assert_allclose(c[:, 0], [0, r, r], atol=1e-15)
    np.testing.assert_allclose(c[:, 2], [-1, 0, 0], atol=1e-15)


@pytest.mark.parametrize("hpr", [(1.0, 0.5, 0.2), (271.0, -30.0, 80.0), (45.0, 10.0, -170.0)])
def test_euler_round_trip(hpr):
    h, p, r = (x * DEG for x in hpr)
    h2, p2, r2 = euler_from_dcm(dcm_from_euler(h, p, r))
    assert abs((h2 - h + math.pi) % (2 * math.pi) - math.pi) < 1e-12
    assert abs(p2 - p) < 1e-12 and abs((r2 - r + math.pi) % (2 * math.pi) - math.pi) < 1e-12


def test_gimbal_outer_turn_is_about_north_at_zero_heading():
    # outer +90: r's up (y) goes to b's right (z, east) ... right-handed about x (north)
    c_rb = gimbal_dcm(0.0, 90 * DEG)
    np.testing.assert_allclose(c_rb @ [0, 1, 0], [0, 0, 1], atol=1e-15)
    # inner +90 about up: r's x (fwd) goes to -z (left), right-handed about y
    np.testing.assert_allclose(gimbal_dcm(90 * DEG, 0.0) @ [1, 0, 0], [0, 0, -1], atol=1e-15)


def test_stacks_of_angles_and_quaternions_give_each_one_s_matrix():
    """gimbal_dcm, quat_to_dcm and heading_rad over arrays: each element as the
    one-at-a-time form (C_r^b = R_x(outer) R_y(inner); a quaternion normalised first)."""
    rng = np.random.default_rng(7)
    inner, outer = rng.uniform(-7.0, 7.0, (2, 50))
    stack = gimbal_dcm(inner, outer)
    assert stack.shape == (50, 3, 3)
    for k in range(50):
        np.testing.assert_allclose(stack[k], rot_x(outer[k]) @ rot_y(inner[k]),
                                   rtol=0, atol=1e-15)
    q = rng.normal(size=(50, 4)) * 3.0
    dcms = quat_to_dcm(q)
    assert dcms.shape == (50, 3, 3)
    for k in range(50):
        np.testing.assert_allclose(dcms[k], quat_to_dcm(q[k]), rtol=0, atol=1e-15)
        np.testing.assert_allclose(dcms[k] @ dcms[k].T, np.eye(3), atol=1e-14)
        assert heading_rad(dcms)[k] == pytest.approx(euler_from_dcm(dcms[k])[0], abs=1e-15)

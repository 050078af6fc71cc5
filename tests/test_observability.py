"""PWCS SVD observability: the error model against hand-integrated formulas, the
degrees against what physics says a path can and cannot observe, and the CLI."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import _forked
import numpy as np
import pytest

from bench.nav.attitude import ARCSEC, rot_x
from bench.nav.error_model import discrete_transition
from bench.nav.error_model import system_matrix as _F
from bench.nav.observability import (
    CALIBRATED_PARAMETERS,
    INDEX,
    PAPER_TABLE1,
    covariance_reduction,
    observability,
)
from bench.path import Path, Step
from drivers.table.base import Axis
from procedures.alignment_paths import rotation_alignment_path, self_calibration_path

G = 9.80
W = 10.0 * math.pi / 180.0     # 10 deg/s


def _propagate_turn_about_north(x0: np.ndarray, times_s: list[float], dt_s: float = 0.02):
    """Error states at ``times_s`` turning about r's x = north at W from r = n (level)."""
    keep = np.r_[0:6, INDEX["dKgx"], INDEX["dKgyx"], INDEX["dKgzx"]]
    x = x0[keep]
    out = {}
    for k in range(int(round(max(times_s) / dt_s))):
        t_mid = (k + 0.5) * dt_s
        c_rn = rot_x(W * t_mid)        # r's (x, y, z) = (N, U, E) at t = 0
        f_r = c_rn.T @ np.array([0.0, G, 0.0])
        # lat 0 and w_ir without Earth rate: only the turn, as in the paper's eq. 4-8
        F = _F(c_rn, np.array([W, 0.0, 0.0]), f_r, np.zeros(3), 0.0, 0.0)
        F[0:3, 0:3] = 0.0
        F[3:6, 3:6] = 0.0
        x = discrete_transition(F[np.ix_(keep, keep)], dt_s, order=6) @ x
        t = round((k + 1) * dt_s, 9)
        if t in times_s:
            out[t] = np.zeros(30)
            out[t][keep] = x
    return out


def test_sawtooth_velocity_matches_hand_integration():
    """Turn about north at w, from the error equation with our convention:
    phi' = -C_r^n dG w  with C_r^n = R_x(w t), dG w = w (0, dKgyx, dKgzx), so
    phi_e(t) = -(dKgyx (1 - cos wt) + dKgzx sin wt);  dVn' = g phi_e (f^n x phi)
    => dVn(t) = -(g / w) ((wt - sin wt) dKgyx + (1 - cos wt) dKgzx)
    (the paper's eq. 6 up to the overall sign, with +(1 - cos) as method.md notes), and
    phi_n = -w t dKgx, dVe' = -g phi_n  =>  dVe(t) = dKgx w g t^2 / 2."""
    x0 = np.zeros(30)
    yx, zx, sx = 25 * ARCSEC, -15 * ARCSEC, 80e-6
    x0[INDEX["dKgyx"]], x0[INDEX["dKgzx"]], x0[INDEX["dKgx"]] = yx, zx, sx
    times = [3.0, 9.0, 18.0, 36.0]
    states = _propagate_turn_about_north(x0, times)
    for t_s in times:
        x = states[t_s]
        wt = W * t_s
        dvn = -(G / W) * ((wt - math.sin(wt)) * yx + (1 - math.cos(wt)) * zx)
        dve = sx * W * G * t_s**2 / 2
        assert x[INDEX["dVn"]] == pytest.approx(dvn, rel=2e-4, abs=1e-9), t_s
        assert x[INDEX["dVe"]] == pytest.approx(dve, rel=2e-4), t_s
    # after a full turn (36 s at 10 deg/s): |dVe| = 2 pi^2 dKgx g / w, as method.md states
    assert abs(states[36.0][INDEX["dVe"]]) == pytest.approx(2 * math.pi**2 * sx * G / W,
                                                            rel=2e-4)


def test_bias_and_tilt_velocity_rates():
    """Level, r = n: dVn' = Vx (bias along north) and dVn' = g phi_e (f^n x phi)."""
    c_rn = np.eye(3)
    F = _F(c_rn, np.zeros(3), np.array([0.0, G, 0.0]), np.zeros(3), 0.5, 0.0)
    assert F[INDEX["dVn"], INDEX["Vx"]] == 1.0
    assert F[INDEX["dVn"], INDEX["phi_e"]] == pytest.approx(G)
    assert F[INDEX["dVe"], INDEX["phi_n"]] == pytest.approx(-G)
    assert F[INDEX["dVu"], INDEX["phi_n"]] == 0.0   # gravity cannot show a tilt in dVu


def _static_path(duration_s: float = 300.0) -> Path:
    return Path("static", duration_s, [])


def _turn_about_y_horizontal() -> Path:
    """Outer to 90 deg (y level, ~east), then forward/reverse azimuth turns about y."""
    steps = [Step(0.0, Axis.OUTER, "move_by", 90.0, 30.0, 30.0)]
    steps += [Step(10.0 + 20.0 * k, Axis.INNER, "move_by", 180.0 * (-1) ** k, 20.0, 20.0)
              for k in range(14)]
    return Path("about-y", 300.0, steps, phases=[(0.0, 10.0, "tilt"), (10.0, 300.0, "turns")])


def test_static_path_cannot_observe_scale_factor_or_misalignment():
    d = observability(_static_path())
    # only Earth rate (7e-5 rad/s) turns the gyros: nothing of dK_G or dG shows
    for name in CALIBRATED_PARAMETERS[3:]:
        assert d[name] < 0.01, (name, d[name])
    # while a static level IMU does see velocity and tilt
    assert d["dVn"] > 0.2 and d["phi_n"] > 0.2 and d["phi_e"] > 0.2


def test_turn_about_horizontal_y_observes_dkgy_and_the_terms_it_drives():
    d = observability(_turn_about_y_horizontal(), phase="turns")  # after the outer move
    assert d["dKgy"] > 0.1
    # rotation about y is sensed by x and z through dKgxy, dKgzy
    assert d["dKgxy"] > 0.1 and d["dKgzy"] > 0.1
    # nothing turns about x or z: their scale factors and the terms they drive stay dark
    for name in ("dKgx", "dKgz", "dKgyx", "dKgzx", "dKgxz", "dKgyz"):
        assert d[name] < 0.01, (name, d[name])


def test_azimuth_rotation_with_y_up_hides_dkgy():
    """dKgy about the vertical is a heading error: gravity cannot see it (eq. 11-12)."""
    d = observability(rotation_alignment_path())
    assert d["dKgy"] < 0.01 and d["dKgx"] < 0.01 and d["dKgz"] < 0.01
    assert d["dKgxy"] > 0.1 and d["dKgzy"] > 0.1


@pytest.mark.parametrize("latitude_deg", [0.0, 39.9, 60.0])
def test_self_calibration_path_observes_every_calibrated_parameter(latitude_deg):
    d = observability(self_calibration_path(), latitude_deg=latitude_deg, phase="calibration")
    weak = {k: round(d[k], 3) for k in CALIBRATED_PARAMETERS if d[k] < 0.1}
    assert not weak, weak
    # the paper's weakest, dKgzx (0.029), is well above it here
    assert d["dKgzx"] > 3 * PAPER_TABLE1["dKgzx"]


def test_covariance_cross_check_agrees_with_the_degrees():
    """With real transitions and a zero-velocity filter, our path pins every calibrated
    parameter (sigma down > 20x) while the azimuth-only baseline leaves the terms its
    geometry hides (dKgx, dKgz, dKgyx, dKgyz, dKgxz, dKgzx) mostly unknown."""
    ours = covariance_reduction(self_calibration_path(), phase="calibration")
    base = covariance_reduction(rotation_alignment_path())
    for name in CALIBRATED_PARAMETERS:
        assert ours[name] < 0.05, (name, ours[name])
    for name in ("dKgx", "dKgz", "dKgyx", "dKgyz", "dKgxz", "dKgzx"):
        assert base[name] > 0.5, (name, base[name])


def test_degrees_do_not_depend_on_segment_length():
    path = self_calibration_path()
    a = observability(path, phase="calibration", segment_s=1.0)
    b = observability(path, phase="calibration", segment_s=0.5)
    for name in CALIBRATED_PARAMETERS:
        assert a[name] == pytest.approx(b[name], rel=0.05, abs=0.01)


def test_unknown_state_and_phase_are_named():
    with pytest.raises(ValueError, match="bogus"):
        observability(_static_path(), state_names=("dVn", "dVu", "dVe", "bogus"))
    with pytest.raises(ValueError, match="no phase 'nope'"):
        observability(self_calibration_path(), phase="nope")


def _bench(*args: str) -> subprocess.CompletedProcess:
    return _forked.run([sys.executable, "-m", "bench", "observability", *args],
                       capture_output=True, text=True, timeout=60)


def test_cli_json_and_table():
    out = _bench("self-calibration", "--json")
    assert out.returncode == 0, out.stderr
    degrees = json.loads(out.stdout)
    assert set(CALIBRATED_PARAMETERS) <= set(degrees)
    assert min(degrees[k] for k in CALIBRATED_PARAMETERS) >= 0.1
    assert max(degrees.values()) == pytest.approx(1.0)
    table = _bench("rotation-alignment", "--latitude", "30")
    assert table.returncode == 0, table.stderr
    line = next(x for x in table.stdout.splitlines() if x.startswith("dKgzx"))
    assert line.split()[2] == "0.029"    # the paper's column beside ours


def test_cli_user_errors_are_one_line_exit_2():
    for args in (("no-such-path",), ("self-calibration", "--latitude", "95")):
        out = _bench(*args)
        assert out.returncode == 2
        assert len(out.stderr.strip().splitlines()) == 1 and "Traceback" not in out.stderr

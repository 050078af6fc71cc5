"""nav-trial: its path, and its navigation chain against the Schuler solution.

The chain is fed the exact increments of a static, non-rotating IMU (Earth rate and
specific force are constant in r, so the increments are constant: no simulator needed),
with and without a known accelerometer bias. Reference: the textbook single-channel
Schuler loop, dVn(t) = b / w_s * sin(w_s t), w_s = sqrt(g / R), with height held.
"""

from __future__ import annotations

import math

import _forked
import numpy as np
import pytest

from bench.errors import ConfigError
from bench.nav.attitude import DEG, dcm_from_euler
from bench.nav.earth import earth_rate_n, gravity, radii
from bench.nav.imu_errors import ImuErrors
from bench.path import Path
from drivers.imu.base import ImuBatch
from procedures import nav_trial
from procedures.nav_trial_navigation import NavigationChain, RestPlan

RATE = 200.0
LAT, LON, H = 39.9 * DEG, 116.4 * DEG, 50.0


def _static_batch(c_rn: np.ndarray, seconds: float, accel_bias_r: np.ndarray) -> ImuBatch:
    n = int(seconds * RATE)
    dt = 1.0 / RATE
    w_r = c_rn.T @ earth_rate_n(LAT)
    f_r = c_rn.T @ np.array([0.0, gravity(LAT, H), 0.0]) + accel_bias_r
    return ImuBatch(np.arange(n, dtype=np.int64), np.tile(w_r * dt, (n, 1)),
                    np.tile(f_r * dt, (n, 1)), np.full(n, 0x77, np.uint8),
                    np.arange(n), np.zeros(n), RATE)


def _split(batch: ImuBatch, sizes: list[int]) -> list[ImuBatch]:
    out, i = [], 0
    while i < len(batch):
        k = sizes[len(out) % len(sizes)]
        sel = np.zeros(len(batch), bool)
        sel[i:i + k] = True
        out.append(batch.select(sel))
        i += k
    return out


@pytest.mark.slow
def test_accelerometer_bias_follows_schuler_and_compensation_removes_it():
    c_rn = dcm_from_euler(1.0 * DEG, 0.5 * DEG, 0.2 * DEG)
    b = 100.0 * 9.80665e-6  # 100 ug along north
    bias_r = c_rn.T @ np.array([b, 0.0, 0.0])
    batch = _static_batch(c_rn, 1800.0, bias_r)
    # uncompensated: Schuler
    chain = NavigationChain(c_rn, ImuErrors(), (LAT, LON, H), 0.0, RATE, record_s=10.0)
    for part in _split(batch, [7, 1000, 33]):
        chain.feed(part)
    res = chain.result()["navigation"]
    hist = chain.history()
    t = hist["time_s"]
    rm, rn = radii(LAT)
    w_s = math.sqrt(gravity(LAT, H) / math.sqrt(rm * rn))
    expected = b / w_s * np.sin(w_s * t)
    err = hist["vel_err_n_mps"][:, 0]
    assert np.max(np.abs(err - expected)) < 0.05 * b / w_s
    assert abs(res["max_abs_velocity_error_mps"]["north"] - np.max(np.abs(expected))) \
        < 0.05 * b / w_s
    assert res["duration_s"] == 1800.0
    # compensated with the right bias (in r, ug): nothing left
    bias_ug = bias_r / 9.80665e-6
    comp = NavigationChain(c_rn, ImuErrors(accel_bias_ug=bias_ug), (LAT, LON, H),
                           0.0, RATE, record_s=10.0)
    comp.feed(batch)
    r2 = comp.result()["navigation"]
    assert r2["max_abs_velocity_error_mps"]["north"] < 1e-4
    assert r2["max_position_error_m"] < 0.1


def test_result_does_not_depend_on_batching_and_skips_alignment_samples():
    c_rn = dcm_from_euler(1.0 * DEG, 0.5 * DEG, 0.2 * DEG)
    batch = _static_batch(c_rn, 200.0, c_rn.T @ np.array([0.0, 0.0, 5e-4]))
    results = []
    for sizes in ([len(batch)], [1, 999, 4001], [10]):
        chain = NavigationChain(c_rn, ImuErrors(), (LAT, LON, H), 50.0, RATE)
        for part in _split(batch, sizes):
            chain.feed(part)
        results.append(chain.result())
    assert results[0] == results[1] == results[2]
    assert results[0]["navigation"]["duration_s"] == 150.0  # starts at 50 s of IMU time


def test_a_last_partial_block_without_a_row_keeps_the_heading_errors():
    # 4003 samples: one whole navigation block with its rows, asked for, then 3 samples
    # that make no row of their own; the heading errors are still those of every row
    c_rn = dcm_from_euler(1.0 * DEG, 0.5 * DEG, 0.2 * DEG)
    batch = _static_batch(c_rn, 4003 / RATE, np.zeros(3))
    chain = NavigationChain(c_rn, ImuErrors(), (LAT, LON, H), 0.0, RATE, Path("rest", 30.0, []))
    chain.feed(batch)
    assert len(chain.history()["heading_err_arcsec"]) == 21  # before the last 3 samples
    nav = chain.result()["navigation"]
    heading = chain.history()["heading_err_arcsec"]
    assert len(heading) == 21 and np.all(np.isfinite(heading))  # at rest: all judged
    assert np.isfinite(nav["heading_drift_arcsec"])


def test_path_is_alignment_then_modulation():
    cfg = {"nav": {"duration_s": 3000.0, "scheme": "classic"}}
    path = nav_trial.build_path(cfg)
    assert path.duration_s == 615.0 + 3000.0
    nav_steps = [s for s in path.steps if s.at_s >= 615.0]
    assert len(nav_steps) == int(3000.0 // 90.0)
    assert all(abs(s.value_deg) == 180.0 for s in nav_steps)
    assert path.phases[-1][2].startswith("navigation")
    with pytest.raises(ConfigError, match="alignment_dir"):
        nav_trial.settings({"procedure": {"nav-trial": {"alignment": "result-dir"}}})


def test_rest_plan_matches_the_ideal_path_profile():
    """Heading is read only where both axes are planned at rest: the bisection plan agrees
    with the path's own profile evaluation (angles there, and never during a move)."""
    path = nav_trial.build_path({"nav": {"duration_s": 3000.0}})
    plan = RestPlan(path)
    t = np.linspace(0.0, path.duration_s, 50001)
    rest, inner, outer = plan.at_rest(t)
    ideal_i, ideal_o = path.angles_deg(t)
    rate_i, rate_o = path.rates_deg_s(t)
    assert 0.5 < rest.mean() < 0.95
    assert not np.any(rest & ((rate_i != 0) | (rate_o != 0)))
    assert np.array_equal(inner[rest], ideal_i[rest])
    assert np.array_equal(outer[rest], ideal_o[rest])


@pytest.mark.slow
def test_truth_alignment_is_perfect_knowledge_so_a_noise_free_trial_stays_at_rest(tmp_path):
    """alignment = truth (the compare noise floor): the self-calibration path's data
    window, then the true attitude and the true sensor errors. With a noise-free sensor
    nothing is left to make a velocity error: what the truth leg shows on a noisy sensor
    is the noise alone."""
    import json
    import sys

    from procedures import modulation

    duration_s = 16 * (modulation.DEFAULT_DWELL_S + modulation.DEFAULT_TURN_S)  # one cycle
    out = tmp_path / "truth"
    p = _forked.run([sys.executable, "-m", "bench", "run", "nav-trial", "--sim", "-q",
                     "--set", "sim.transport=direct", "--set", f"nav.duration_s={duration_s:g}",
                     "--set", "procedure.nav-trial.alignment=truth", "--out", str(out)],
                    capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    res = json.loads((out / "result.json").read_text())
    nav = res["navigation"]
    assert res["alignment"]["source"] == "truth"
    assert nav["start_s"] == 615.0 and nav["duration_s"] == duration_s
    v = nav["max_abs_velocity_error_mps"]
    # the self-calibration leg of the same trial reaches ~1e-4 m/s (test_compare.py)
    assert v["north"] < 2e-5 and v["east"] < 2e-5, v
    assert abs(nav["heading_error_arcsec"]["start"]) < 1e-3


@pytest.mark.slow
def test_a_truth_alignment_with_a_heading_error_gives_its_north_velocity_error(tmp_path):
    """truth_heading_offset_arcsec: on a noise-free sensor a heading error psi alone makes
    the north velocity error of the textbook error model on a still base, R W cos(lat) psi
    (1 - cos(w_s t)) (Schuler frequency w_s = sqrt(g / R)); the east error stays small."""
    import json
    import math
    import sys

    from procedures import modulation

    duration_s = 16 * (modulation.DEFAULT_DWELL_S + modulation.DEFAULT_TURN_S)  # one cycle
    out = tmp_path / "offset"
    p = _forked.run([sys.executable, "-m", "bench", "run", "nav-trial", "--sim", "-q",
                     "--set", "sim.transport=direct", "--set", f"nav.duration_s={duration_s:g}",
                     "--set", "procedure.nav-trial.alignment=truth",
                     "--set", "procedure.nav-trial.truth_heading_offset_arcsec=40",
                     "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    res = json.loads((out / "result.json").read_text())
    nav = res["navigation"]
    assert nav["heading_error_arcsec"]["start"] == pytest.approx(40.0, abs=1e-3)
    r_m, g, w_ie = 6.371e6, 9.80, 7.292115e-5
    from bench.settings import load_config

    lat = math.radians(load_config(str(out / "config.toml")).settings.site.latitude_deg)
    psi, w_s = math.radians(40.0 / 3600.0), math.sqrt(g / r_m)
    want = r_m * w_ie * math.cos(lat) * psi * (1.0 - math.cos(w_s * duration_s))
    v = nav["max_abs_velocity_error_mps"]
    assert 0.8 * want < v["north"] < 1.2 * want, (v, want)
    assert v["east"] < 0.2 * want, (v, want)
    assert "(velocity_error.png)" in (out / "report.md").read_text()  # the figure
    assert (out / "velocity_error.png").stat().st_size > 5000


def test_truth_alignment_needs_the_simulated_sensor():
    chain = nav_trial.TrialChain({"procedure": {"nav-trial": {"alignment": "truth"}}})
    n = chain.align_end_index + 1  # the alignment's end: no simulated truth to take
    with pytest.raises(ConfigError, match="alignment=truth.*--sim"):
        chain.feed(ImuBatch(np.arange(n - 1, n), np.zeros((1, 3)), np.zeros((1, 3)),
                            np.zeros(1, np.uint8), np.arange(1), np.zeros(1)))


def test_truth_alignment_on_hardware_is_refused_before_anything_moves(tmp_path):
    import sys

    out = tmp_path / "hw"
    # the first nav-trial on hardware of a checkout (a clean clone's) first makes a
    # simulated run of the same settings to compile its chain (bench/first_run.py): 1 s
    # of navigation instead of 3.3 h keeps that run short; the refusal does not use it
    p = _forked.run([sys.executable, "-m", "bench", "run", "nav-trial", "-q",
                     "--set", "procedure.nav-trial.alignment=truth",
                     "--set", "nav.duration_s=1", "--out", str(out)],
                    capture_output=True, text=True, timeout=60)
    assert p.returncode == 2, p.stderr
    assert "expected --sim" in p.stderr and "Traceback" not in p.stderr
    assert (out / "raw" / "table.log").read_text() == ""  # no command sent

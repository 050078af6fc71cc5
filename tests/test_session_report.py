"""The alignment chain's history becomes the report's convergence figure on the
filter's own time axis (the reverse pass, then forward)."""

from __future__ import annotations

import numpy as np

from bench.session import _convergence_history


def test_convergence_history_runs_on_filter_time_with_truth():
    t = np.array([300.0, 200.0, 100.0, 0.0, 100.0, 200.0, 350.0])  # reverse, then forward
    sig = np.linspace(50.0, 1.0, t.size)[:, None] * np.ones((1, 3))
    history = {"t_s": t, "groups": {
        "accel_bias_ug": {"names": ["x", "y", "z"], "values": np.zeros((t.size, 3)),
                          "sigmas": sig},
        "gyro_drift_deg_h": {"names": ["x", "y", "z"], "values": np.zeros((t.size, 3)),
                             "sigmas": sig}}}
    result = {"calibration": {"accel_bias_ug": {"x": 1.0, "y": 2.0, "z": 3.0}},
              "truth": {"calibration": {"accel_bias_ug": {"x": 80.0, "y": 95.0, "z": 70.0}}}}
    h = _convergence_history(history, result)["calibration"]
    assert np.array_equal(h["time_s"], [0.0, 100.0, 200.0, 300.0, 400.0, 500.0, 650.0])
    assert set(h["estimates"]) == {"accel bias x", "accel bias y", "accel bias z"}
    assert h["truth"]["accel bias y"] == 95.0 and h["units"]["accel bias z"] == "ug"
    assert np.array_equal(h["sigma"]["accel bias x"], sig[:, 0])


def test_a_nav_trials_report_has_its_velocity_error_figure_beside_the_convergence(tmp_path):
    """A nav-trial's chain history is its alignment's (filter groups) plus the navigation
    after it: the report draws both, the velocity error labelled by the alignment."""
    from bench.run_report import write_run_report

    t = np.array([300.0, 150.0, 0.0, 150.0, 300.0])
    sig = np.linspace(50.0, 1.0, t.size)[:, None] * np.ones((1, 3))
    tn = np.linspace(0.0, 3600.0, 200)
    vel = np.stack([1e-3 * np.sin(tn / 800.0), 0 * tn, -1e-3 * np.sin(tn / 900.0)], axis=1)

    class Trial:
        def history(self) -> dict:
            return {"t_s": t, "groups": {"accel_bias_ug": {
                        "names": ["x", "y", "z"], "values": np.zeros((t.size, 3)),
                        "sigmas": sig}},
                    "self_calibration": {"time_s": tn, "vel_err_n_mps": vel,
                                         "pos_err_m": np.zeros(tn.size)}}

    result = {"procedure": "nav-trial", "status": "completed",
              "calibration": {"accel_bias_ug": {"x": 1.0, "y": 2.0, "z": 3.0}}}
    write_run_report(tmp_path, result, Trial(), None)
    report = (tmp_path / "report.md").read_text()
    assert "(velocity_error.png)" in report and "(convergence_calibration.png)" in report
    assert (tmp_path / "velocity_error.png").stat().st_size > 5000


def test_an_alignment_without_calibration_gets_its_attitude_and_bias_convergence():
    """rotation-alignment calibrates nothing: its figure is the alignment filter's
    attitude band and the two biases it estimates, with their truth; a history that
    never runs backwards stays on IMU time."""
    t = np.array([0.0, 100.0, 200.0, 300.0])
    sig = np.linspace(50.0, 1.0, t.size)[:, None] * np.ones((1, 3))
    group = {"names": ["x", "y", "z"], "values": np.ones((t.size, 3)), "sigmas": sig}
    history = {"t_s": t, "groups": {
        "attitude_error_arcsec": {"names": ["n", "u", "e"], "values": np.zeros((t.size, 3)),
                                  "sigmas": sig},
        "gyro_drift_deg_h": group, "accel_bias_ug": group, "gyro_scale_factor_ppm": group}}
    result = {"alignment": {"heading_deg": 1.0, "gyro_drift_deg_h": {"x": 0.02},
                            "accel_bias_ug": {"x": 80.0}},
              "truth": {"alignment": {"gyro_drift_deg_h": {"x": 0.02, "y": 0.01, "z": -0.015}}}}
    out = _convergence_history(history, result)
    assert list(out) == ["alignment"]
    h = out["alignment"]
    assert set(h["estimates"]) == {f"{g} {c}" for g, cs in (("attitude", "nue"),
                                                             ("gyro drift", "xyz"),
                                                             ("accel bias", "xyz")) for c in cs}
    assert h["units"]["attitude u"] == "arcsec" and h["units"]["gyro drift z"] == "deg/h"
    assert h["truth"] == {"gyro drift x": 0.02, "gyro drift y": 0.01, "gyro drift z": -0.015}
    assert np.array_equal(h["time_s"], t) and h["xlabel"] == "IMU time, s"
    # a calibration's history keeps its own figure only
    result["calibration"] = {"gyro_scale_factor_ppm": {"x": 1.0}}
    assert list(_convergence_history(history, result)) == ["calibration"]

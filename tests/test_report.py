"""report.md tables and PNG figures: right numbers in the right cells, plots that show it."""

from __future__ import annotations

import numpy as np
from matplotlib.colors import to_rgb
from matplotlib.image import imread

from bench.report import write_report
from procedures.modulation import modulation_path


def _result() -> dict:
    return {
        "procedure": "self-calibration", "status": "completed", "backend": "sim",
        "calibration": {
            "accel_bias_ug": {"x": 80.5, "y": 95.0, "z": 69.0},
            "gyro_scale_factor_ppm": {"x": 80.1, "y": -95.0, "z": -120.0},
            "gyro_misalignment_arcsec": {"xy": 15.2, "xz": 18, "yx": -30, "yz": 20,
                                         "zx": 25, "zy": -15},
            "sigma": {"accel_bias_ug": {"x": 0.5, "y": 0.5, "z": 0.5}},
        },
        "alignment": {"heading_deg": 1.0001, "pitch_deg": 0.5, "roll_deg": 359.99995,
                      "sigma": {"heading_arcsec": 2.0, "pitch_arcsec": 1.0, "roll_arcsec": 1.0}},
        "truth": {
            "calibration": {"accel_bias_ug": {"x": 80.0, "y": 95.0, "z": 70.0},
                            "gyro_scale_factor_ppm": {"x": 80.0, "y": -95.0, "z": -120.0},
                            "gyro_misalignment_arcsec": {"xy": 15.0}},
            "alignment": {"heading_deg": 1.0, "pitch_deg": 0.5, "roll_deg": 0.0},
        },
    }


def _row(text: str, start: str) -> list[str]:
    line = next(ln for ln in text.splitlines() if ln.startswith(f"| {start} |"))
    return [c.strip() for c in line.strip("|").split("|")]


def test_tables_4_and_5_hold_estimate_truth_residual(tmp_path):
    report = write_report(tmp_path, _result())
    text = report.read_text()
    assert "Table 4" in text and "Table 5" in text
    assert "Table 6" not in text  # no navigation group: no navigation table
    row = _row(text, "accelerometer bias z")
    assert float(row[2]) == 69.0 and float(row[3]) == 70.0 and float(row[4]) == -1.0
    assert float(_row(text, "gyro misalignment xy")[4]) == 0.2
    # no truth for xz: residual is shown as missing, not as zero
    assert _row(text, "gyro misalignment xz")[4] == "-"
    # 0.0001 deg = 0.36"; roll 359.99995 deg against 0 deg wraps to -0.18"
    assert abs(float(_row(text, "heading")[3]) - 0.36) < 1e-6
    assert abs(float(_row(text, "roll")[3]) + 0.18) < 1e-6


def _colour_fraction(png, colour: str, tol: float = 0.08) -> float:
    img = imread(png)[..., :3]
    return float(np.mean(np.all(np.abs(img - np.array(to_rgb(colour))) < tol, axis=-1)))


def test_compare_report_has_tables_6_8_and_velocity_plot_of_both_legs(tmp_path):
    t = np.linspace(0, 3600, 500)
    big = np.stack([0.8 * np.sin(t / 800), 0 * t, -0.7 * np.sin(t / 900)], axis=1)
    small = big * 0.01
    leg = lambda v: {"navigation": {"duration_s": 3600.0, "max_abs_velocity_error_mps":
                                    {"north": float(np.abs(v[:, 0]).max()),
                                     "east": float(np.abs(v[:, 2]).max())},
                                    "max_position_error_m": 10.0}}
    result = {"procedure": "compare", "status": "completed",
              "self_calibration": leg(small), "rotation_alignment": leg(big),
              "improvement": {"north": 0.99, "east": 0.99}}
    hist = {"self_calibration": {"time_s": t, "vel_err_n_mps": small},
            "rotation_alignment": {"time_s": t, "vel_err_n_mps": big}}
    text = write_report(tmp_path, result, hist).read_text()
    assert "Table 6" in text and "Table 8" in text and "99.00 %" in text
    png = tmp_path / "velocity_error.png"
    assert "velocity_error.png" in text and png.stat().st_size > 5000
    # both alignments' lines are drawn (colours of the two legs)
    red, blue = _colour_fraction(png, "tab:red"), _colour_fraction(png, "tab:blue")
    assert red > 1e-3 and blue > 1e-4


def test_path_and_convergence_plots_show_their_data(tmp_path):
    path = modulation_path("improved", duration_s=16 * 90.0)
    t = np.linspace(0, 350, 200)
    sigma = 50 * np.exp(-t / 50) + 0.1
    hist = {"self_calibration": {"time_s": t, "estimates": {"dKgx": 80 * (1 - np.exp(-t / 40))},
                                 "sigma": {"dKgx": sigma}, "truth": {"dKgx": 80.0},
                                 "units": {"dKgx": "ppm"}}}
    text = write_report(tmp_path, {"procedure": "nav-trial", "status": "completed"},
                        hist, path).read_text()
    assert "rotation_path.png" in text and "convergence_self_calibration.png" in text
    # the path figure draws both axes; the outer axis swings to +-180 deg, inner to 720
    png = tmp_path / "rotation_path.png"
    assert _colour_fraction(png, "tab:green") > 1e-3
    assert _colour_fraction(png, "tab:purple") > 1e-3
    # the 3-sigma band (light fill of C0) is wide at the start: visible area
    conv = imread(tmp_path / "convergence_self_calibration.png")[..., :3]
    band = np.array(to_rgb("C0")) * 0.15 + 0.85  # alpha 0.15 over white
    assert np.mean(np.all(np.abs(conv - band) < 0.05, axis=-1)) > 5e-3


def _rows_span(png, colour: str, tol: float = 0.08, rows: slice = slice(None)) -> float:
    """Vertical extent (pixels, 2nd-98th percentile) of the pixels of one colour."""
    img = imread(png)[rows, :, :3]
    hit = np.all(np.abs(img - np.array(to_rgb(colour))) < tol, axis=-1)
    r = np.nonzero(hit)[0]
    if r.size < 20:
        return 0.0
    lo, hi = np.percentile(r, [2, 98])
    return float(hi - lo)


def test_velocity_plot_shows_the_smaller_error_as_the_flatter_line(tmp_path):
    """Self-calibration's curve 1/50 the size of the baseline's: on shared axes its line
    spans a small fraction of the height the baseline's spans, in both panels."""
    t = np.linspace(0, 3.3 * 3600, 800)
    big = np.stack([0.9 * np.sin(t / 900), 0 * t, -0.8 * np.sin(t / 1300)], axis=1)
    small = big / 50.0
    hist = {"self_calibration": {"time_s": t, "vel_err_n_mps": small},
            "rotation_alignment": {"time_s": t, "vel_err_n_mps": big}}
    write_report(tmp_path, {"procedure": "compare", "status": "completed"}, hist)
    png = tmp_path / "velocity_error.png"
    h = imread(png).shape[0]
    for panel in (slice(0, h // 2), slice(h // 2, h)):  # north on top, east below
        red = _rows_span(png, "tab:red", rows=panel)
        blue = _rows_span(png, "tab:blue", rows=panel)
        assert red > 60 and blue < 0.15 * red, (red, blue)


def test_path_plot_heights_follow_the_angle_ranges(tmp_path):
    path = modulation_path("improved", duration_s=16 * 90.0)
    write_report(tmp_path, {"procedure": "nav-trial", "status": "completed"}, {}, path)
    inner, outer = path.angles_deg(np.linspace(0, path.duration_s, 4000))
    png = tmp_path / "rotation_path.png"
    ratio = _rows_span(png, "tab:purple") / _rows_span(png, "tab:green")
    expect = np.ptp(outer) / np.ptp(inner)
    assert 0.05 < expect < 0.95
    assert abs(ratio - expect) < 0.1 * expect + 0.03, (ratio, expect)


def test_convergence_band_narrows_as_sigma_falls(tmp_path):
    t = np.linspace(0, 350, 300)
    sigma = 30 * np.exp(-t / 40) + 0.2
    hist = {"sc": {"time_s": t, "estimates": {"dKgx": 80 + 0 * t}, "sigma": {"dKgx": sigma},
                   "units": {"dKgx": "ppm"}}}
    write_report(tmp_path, {"procedure": "self-calibration", "status": "completed"}, hist)
    img = imread(tmp_path / "convergence_sc.png")[..., :3]
    band = np.array(to_rgb("C0")) * 0.15 + 0.85  # alpha 0.15 over white
    hit = np.all(np.abs(img - band) < 0.04, axis=-1)
    cols = np.nonzero(hit.any(axis=0))[0]
    first, last = cols[: max(3, cols.size // 20)], cols[-max(3, cols.size // 20):]
    height_start = hit[:, first].sum(axis=0).mean()
    height_end = hit[:, last].sum(axis=0).mean()
    assert height_start > 50 and height_end < 0.2 * height_start, (height_start, height_end)


def test_19_position_report_has_the_reference_table_7_in_sigmas_and_the_truth_basis():
    """A calibration-19pos result (reference + its self-calibration) renders the
    reference's Table 4 with its truth statement, Table 7 with each difference over its
    1-sigma, and the self-calibration's Table 4 saying what its bias estimate is of."""
    from bench.report import render

    ref = {"accel_bias_ug": {"x": 78.0}, "sigma": {"accel_bias_ug": {"x": 3.0}},
           "refers_to": {"accel_bias_ug": "constant"}}
    sc = {"calibration": {"accel_bias_ug": {"x": 89.0}, "sigma": {"accel_bias_ug": {"x": 2.5}},
                          "refers_to": {"accel_bias_ug": "constant + bias instability at 350 s"}}}
    res = {"procedure": "calibration-19pos", "status": "completed", "calibration": ref,
           "self_calibration": sc, "agreement_bounds": {"accel_bias_ug": 8.0},
           "agreement": {"difference": {"accel_bias_ug": {"x": 11.0}},
                         "sigma": {"accel_bias_ug": {"x": 6.3}},
                         "difference_over_sigma": {"accel_bias_ug": {"x": 11.0 / 6.3}}},
           "truth": {"calibration": {"accel_bias_ug": {"x": 80.0}},
                     "basis": {"calibration": "constant"}}}
    text = "\n".join(render(res))
    assert text.count("## Table 4") == 2 and "## Table 7" in text
    assert "| accelerometer bias x | ug | 78 | 89 | 11 | 6.3 | 1.75 | 8 | NO |" in text
    assert "Truth: the constant part" in text
    assert "Every estimate and its 1-sigma refer to the constant part." in text
    assert "accelerometer bias: constant + bias instability at 350 s" in text
    assert "| accelerometer bias x | ug | 89 | 80 | 9 | 2.5 |" in text

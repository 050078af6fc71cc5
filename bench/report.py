"""report.md for a person: the paper-style tables that apply, and PNG plots beside it.

``write_report(out_dir, result, histories=None, path=None)`` takes the result.json dict
(cli.md) and, optionally, the chains' histories (for convergence and velocity-error
plots, see bench/plots.py for the accepted shapes) and the rotation Path. Tables:
4 calibration estimate vs truth vs residual, 5 alignment, 6 largest velocity errors,
7 19-position vs self-calibration, 8 improvement, and the spin-check's turns. A table
whose groups are absent is left out; a figure whose data is absent is left out.
"""

from __future__ import annotations

import math
from pathlib import Path as FsPath
from typing import Any

from bench.nav.imu_errors import AXIS_KEYS, GYRO_MISALIGNMENT_KEYS

CAL_GROUPS = (
    ("accel_bias_ug", "accelerometer bias", "ug", AXIS_KEYS),
    ("gyro_scale_factor_ppm", "gyro scale factor", "ppm", AXIS_KEYS),
    ("gyro_misalignment_arcsec", "gyro misalignment", "\"", GYRO_MISALIGNMENT_KEYS),
    ("gyro_drift_deg_h", "gyro drift", "deg/h", AXIS_KEYS),
    ("accel_scale_factor_ppm", "accelerometer scale factor", "ppm", AXIS_KEYS),
    ("accel_misalignment_arcsec", "accelerometer misalignment", "\"", ("yx", "zx", "zy")),
)


def _num(v: Any, digits: int = 4) -> str:
    if v is None:
        return "-"
    try:
        x = float(v)
    except (TypeError, ValueError):
        return str(v)
    if not math.isfinite(x):
        return str(x)
    return f"{x:.{digits}g}" if abs(x) >= 1e-3 or x == 0 else f"{x:.3e}"


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return out


def table_calibration(result: dict) -> list[str]:
    """Table 4: each estimated term, its truth (sim) and residual, and the filter sigma."""
    cal = result.get("calibration")
    if not cal:
        return []
    truth = (result.get("truth") or {}).get("calibration") or result.get("truth") or {}
    sigma = cal.get("sigma", {})
    rows = []
    for key, label, unit, comps in CAL_GROUPS:
        est = cal.get(key)
        if not isinstance(est, dict):
            continue
        for c in comps:
            if c not in est:
                continue
            t = (truth.get(key) or {}).get(c)
            res = None if t is None else float(est[c]) - float(t)
            rows.append([f"{label} {c}", unit, _num(est[c], 6), _num(t, 6), _num(res),
                         _num((sigma.get(key) or {}).get(c))])
    if not rows:
        return []
    return (["## Table 4. Calibration: estimate, truth, residual", ""] + truth_statement(result)
            + _table(["term", "unit", "estimate", "truth", "residual", "1-sigma"], rows)
            + [""])


def truth_statement(result: dict) -> list[str]:
    """What the truth and the estimates refer to: the constant part of the sensor errors,
    or that plus the bias-instability state at a time (result.json ``truth.basis`` and
    ``calibration.refers_to``)."""
    cal = result.get("calibration") or {}
    refers = cal.get("refers_to") or {}
    basis = ((result.get("truth") or {}).get("basis") or {}).get("calibration")
    out = []
    labels = {key: label for key, label, _, _ in CAL_GROUPS}
    with_state = {k: v for k, v in basis.items() if v != "constant"} \
        if isinstance(basis, dict) else {}
    if basis == "constant":
        out.append("Truth: the constant part of the simulated sensor errors (without the "
                   "bias-instability state).")
    elif with_state:
        out.append("Truth: the constant part of the simulated sensor errors, except: "
                   + "; ".join(f"{labels.get(k, k)}: {v}" for k, v in with_state.items())
                   + " (the simulated bias-instability state at that time added).")
    if refers:
        other = {k: v for k, v in refers.items() if v != "constant"}
        if other and all(with_state.get(k) == v for k, v in other.items()):
            out.append("Estimates of the constant part, except: " + "; ".join(
                f"{labels.get(k, k)}: {v}" for k, v in other.items())
                + ". Their truth is the same quantity: every residual compares like "
                "with like.")
        elif other:
            out.append("Estimates of the constant part, except: " + "; ".join(
                f"{labels.get(k, k)}: {v}" for k, v in other.items())
                + ". Their residual against the constant truth includes that state, "
                "which their 1-sigma does not cover.")
        else:
            out.append("Every estimate and its 1-sigma refer to the constant part.")
    return out + [""] if out else []


def table_alignment(result: dict) -> list[str]:
    """Table 5: heading, pitch, roll estimated vs true, and the error in arcsec."""
    al = result.get("alignment")
    if not al or "heading_deg" not in al:
        return []
    truth = (result.get("truth") or {}).get("alignment") or {}
    sigma = al.get("sigma", {})
    rows = []
    for name in ("heading", "pitch", "roll"):
        est = al.get(f"{name}_deg")
        t = truth.get(f"{name}_deg")
        err = None
        if est is not None and t is not None:
            err = ((float(est) - float(t) + 180.0) % 360.0 - 180.0) * 3600.0
        rows.append([name, _num(est, 8), _num(t, 8), _num(err), _num(sigma.get(f"{name}_arcsec"))])
    out = (["## Table 5. Alignment", ""]
           + _table(["angle", "estimate, deg", "truth, deg", "error, \"", "1-sigma, \""], rows)
           + [""])
    extra = []
    for key, label, unit in (("gyro_drift_deg_h", "gyro drift", "deg/h"),
                             ("accel_bias_ug", "accelerometer bias", "ug")):
        est = al.get(key)
        if isinstance(est, dict):
            t = truth.get(key) or {}
            for c in AXIS_KEYS:
                if c in est:
                    tc = t.get(c)
                    extra.append([f"{label} {c}", unit, _num(est[c], 6), _num(tc, 6),
                                  _num(None if tc is None else float(est[c]) - float(tc))])
    if extra:
        out += _table(["term (alignment filter)", "unit", "estimate", "truth", "residual"],
                      extra) + [""]
    return out


def table_navigation(results: dict[str, dict]) -> list[str]:
    """Table 6: largest velocity (and position) errors of each navigation trial."""
    rows = []
    for label, res in results.items():
        nav = res.get("navigation")
        if not nav:
            continue
        v = nav.get("max_abs_velocity_error_mps", {})
        rows.append([label, _num(nav.get("duration_s")), _num(v.get("north")),
                     _num(v.get("east")), _num(nav.get("max_position_error_m")),
                     _num(nav.get("heading_drift_arcsec"))])
    if not rows:
        return []
    return (["## Table 6. Navigation: largest velocity errors", ""]
            + _table(["alignment", "duration, s", "north, m/s", "east, m/s",
                      "position, m", "heading drift, \""], rows) + [""])


def table_improvement(result: dict) -> list[str]:
    """Table 8: fractional reduction of the largest north and east velocity errors."""
    imp = result.get("improvement")
    if not imp:
        return []
    floor = result.get("improvement_at_noise_floor") or {}
    rows = []
    for axis in ("north", "east"):
        if imp.get(axis) is None:
            continue
        row = [axis, f"{100.0 * float(imp[axis]):.2f} %"]
        if floor:
            row.append("-" if floor.get(axis) is None else f"{100.0 * float(floor[axis]):.2f} %")
        rows.append(row)
    head = ["velocity", "reduction of the largest error"]
    note: list[str] = []
    if floor:
        head.append("at the noise floor (truth leg)")
        note = ["The truth leg navigates the self-calibration leg's data window from the "
                "true attitude with the true sensor errors removed: what is left is sensor "
                "noise, and no alignment can do better.", ""]
    return (["## Table 8. Improvement from self-calibration", ""] + _table(head, rows)
            + [""] + note)


def table_19pos(result: dict) -> list[str]:
    """Table 7: 19-position systematic calibration beside self-calibration."""
    ref = result.get("calibration")
    other = (result.get("self_calibration") or {}).get("calibration")
    if not ref or not other:
        return []
    bounds = result.get("agreement_bounds", {})
    agree = result.get("agreement") or {}
    rows = []
    for key, label, unit, comps in CAL_GROUPS[:3]:
        a, b = ref.get(key) or {}, other.get(key) or {}
        for c in comps:
            if c in a and c in b:
                d = float(b[c]) - float(a[c])
                bound = bounds.get(key)
                ok = "" if bound is None else ("yes" if abs(d) <= bound else "NO")
                sd = (agree.get("sigma") or {}).get(key, {}).get(c)
                z = (agree.get("difference_over_sigma") or {}).get(key, {}).get(c)
                rows.append([f"{label} {c}", unit, _num(a[c], 6), _num(b[c], 6), _num(d),
                             _num(sd, 3), _num(z, 3), _num(bound), ok])
    if not rows:
        return []
    note = ["Both as estimates of the constant errors, from independent data: the 1-sigma "
            "of the difference is the root sum square of the two (with the stationary "
            "bias instability added to an estimate that follows the bias at a time).", ""]
    return (["## Table 7. 19-position systematic calibration vs self-calibration", ""] + note
            + _table(["term", "unit", "19-position", "self-calibration", "difference",
                      "1-sigma of difference", "difference / sigma", "bound",
                      "within bound"], rows) + [""])


def table_spin_check(result: dict) -> list[str]:
    """The spin-check's verdict, and each turn as the gyros saw it against the table."""
    sc = result.get("spin_check")
    if not isinstance(sc, dict):
        return []
    tol = sc.get("tolerance_deg")

    def xyz(v: Any) -> str:  # to a thousandth of a degree: the tolerance is ~1 deg
        vals = [(v or {}).get(c) for c in "xyz"]
        return " ".join("-" if a is None else f"{float(a) + 0.0:.3f}" for a in vals)

    rows = []
    for t in sc.get("turns") or []:
        diff = t.get("max_abs_difference_deg")
        ok = "" if diff is None or tol is None else ("yes" if diff <= tol else "NO")
        rows.append([str(t.get("turn", "?")), xyz(t.get("measured_deg")),
                     xyz(t.get("expected_deg")), _num(diff), ok])
    whole = sc.get("max_abs_difference_deg")
    rows.append(["whole path (rotation vector)", xyz(sc.get("rotation_vector_deg")),
                 xyz(sc.get("expected_rotation_vector_deg")), _num(whole), ""])
    verdict = "passed" if sc.get("passed") else "FAILED"
    return ([f"## Spin check: {verdict}", "",
             f"Each turn's rotation as the gyros integrated it (sensor axes x y z) against "
             f"the table's commanded turn; tolerance {_num(tol)} deg.", ""]
            + _table(["turn", "gyros x y z, deg", "table x y z, deg",
                      "largest difference, deg", "within tolerance"], rows) + [""])


def _header(result: dict) -> list[str]:
    out = [f"# {result.get('procedure', 'run')}: {result.get('status', '?')}", ""]
    facts = []
    for key in ("backend", "duration_s", "reason"):
        if result.get(key) is not None:
            facts.append(f"- {key}: {result[key]}")
    imu = result.get("imu")
    if imu:
        facts.append("- imu: " + ", ".join(f"{k} {v}" for k, v in imu.items()))
    return out + facts + [""]


def render(result: dict) -> list[str]:
    """The markdown lines of the tables for one result (or a compare result)."""
    lines = _header(result)
    if isinstance(result.get("agreement"), dict):  # calibration-19pos with its comparison
        lines += table_calibration(result) + table_19pos(result)
        leg = result.get("self_calibration")
        if isinstance(leg, dict):  # the same sensor: the same truth
            sub = table_calibration({**leg, "truth": result.get("truth")})
            lines += ["## self-calibration (same sensor)", ""] + sub if sub else []
        return lines
    legs = {k: result[k] for k in ("self_calibration", "rotation_alignment", "noise_floor")
            if isinstance(result.get(k), dict)}
    if legs:
        lines += table_navigation({k.replace("_", " "): v for k, v in legs.items()})
        lines += table_improvement(result)
        for name, leg in legs.items():
            sub = table_calibration(leg) + table_alignment(leg)
            if sub:
                lines += [f"## {name.replace('_', ' ')} leg", ""] + sub
        return lines
    lines += table_calibration(result)
    lines += table_19pos(result)
    lines += table_alignment(result)
    lines += table_navigation({"this run": result})
    lines += table_spin_check(result)
    return lines


def write_report(out_dir: str | FsPath, result: dict, histories: dict | None = None,
                 path: Any = None) -> FsPath:
    """Write out_dir/report.md (and PNG plots next to it); return the report's path."""
    out = FsPath(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    lines = render(result)
    from bench import plots  # matplotlib is heavy: import only when a report is written

    figures = plots.make_figures(out, result, histories or {}, path)
    if figures:
        lines += ["## Figures", ""]
        for title, name in figures:
            lines += [f"### {title}", "", f"![{title}]({name})", ""]
    report = out / "report.md"
    report.write_text("\n".join(lines) + "\n")
    return report

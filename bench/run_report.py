"""report.md of a run: the chain's histories in the report's form, and the writing of it,
which never changes the result. Interrupted, it falls back to the tables alone."""

from __future__ import annotations

import logging
import sys
from pathlib import Path as FsPath
from typing import Any

log = logging.getLogger("bench.session")

_CONVERGENCE_GROUPS = {"accel_bias_ug": ("accel bias", "ug"),
                       "gyro_scale_factor_ppm": ("gyro SF", "ppm"),
                       "gyro_misalignment_arcsec": ("gyro mis", "arcsec")}
# an alignment without calibration: the attitude error (its estimate is fed back, so
# zero, with its band) and the two biases it estimates
_ALIGNMENT_GROUPS = {"attitude_error_arcsec": ("attitude", "arcsec"),
                     "gyro_drift_deg_h": ("gyro drift", "deg/h"),
                     "accel_bias_ug": ("accel bias", "ug")}


def convergence_history(history: dict, result: dict) -> dict:
    """An alignment chain's estimate/sigma history in the report's form, on the filter's
    own time axis (a calibration's reverse pass, t_s back to 0, then forward from 0):
    the calibration terms when it calibrated, else the alignment filter's attitude,
    gyro drift and accelerometer bias (rotation-alignment)."""
    import numpy as np

    t = np.asarray(history["t_s"], dtype=float)
    if t.size < 2:
        return {}
    steps = np.diff(t)
    reverse = bool(np.any(steps < 0))
    elapsed = np.concatenate([[0.0], np.cumsum(np.abs(steps))]) if reverse else t
    xlabel = ("filter time (reverse pass from t_s to 0, then forward), s" if reverse
              else "IMU time, s")
    part, groups = (("calibration", _CONVERGENCE_GROUPS) if result.get("calibration")
                    else ("alignment", _ALIGNMENT_GROUPS))
    done = result.get(part) or {}
    truth = (result.get("truth") or {}).get(part) or {}
    est, sig, tru, units = {}, {}, {}, {}
    for group, (name_of, unit) in groups.items():
        g = history["groups"].get(group)
        if not g or (group not in done and group != "attitude_error_arcsec"):
            continue
        for k, name in enumerate(g["names"]):
            key = f"{name_of} {name}"
            est[key] = np.asarray(g["values"])[:, k]
            sig[key] = np.asarray(g["sigmas"])[:, k]
            units[key] = unit
            if name in (truth.get(group) or {}):
                tru[key] = truth[group][name]
    if not est:
        return {}
    return {part: {"time_s": elapsed, "estimates": est, "sigma": sig, "truth": tru,
                   "units": units, "xlabel": xlabel}}


def write_run_report(out_dir: FsPath, result: dict, chain: Any, path: Any) -> None:
    """report.md with its figures; a problem is logged and never changes the result."""
    from bench.report import write_report

    try:
        histories = chain.history() if chain is not None else None
        if isinstance(histories, dict) and "groups" in histories:  # an alignment chain
            navs = {k: h for k, h in histories.items()  # a nav-trial's navigation after it
                    if isinstance(h, dict) and "vel_err_n_mps" in h}
            histories = {**convergence_history(histories, result), **navs}
        write_report(out_dir, result, histories or None, path=path)
    except Exception as exc:  # noqa: BLE001 - a report problem never changes the result
        log.warning("report.md not written: %s", exc)
        print(f"bench: report.md not written: {exc}", file=sys.stderr)


def write_tables_only(out_dir: FsPath, result: dict) -> None:
    """report.md with the tables and no figures: quick, for a run stopped meanwhile."""
    from bench.report import render
    from bench.run_record import write_atomic

    try:
        write_atomic(FsPath(out_dir) / "report.md", "\n".join(render(result)) + "\n")
    except Exception as exc:  # noqa: BLE001 - a report problem never changes the result
        print(f"bench: report.md not written: {exc}", file=sys.stderr)

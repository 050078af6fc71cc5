"""result.json (cli.md): the terminal record every run writes, whatever way it ends.

Keys are snake_case with units in the name. The processing groups (``calibration``,
``alignment``, ``navigation``, ``observability``, ...) come from the procedure's chain
as they are; a group the chain does not produce is absent. ``truth`` (simulated runs)
carries the same groups and keys as the processing, true values from the world.
"""

from __future__ import annotations

import json
import math
import os
import re
from pathlib import Path as FsPath
from typing import TYPE_CHECKING, Any

import numpy as np

from drivers.imu.base import ImuHealth

if TYPE_CHECKING:
    from bench.contracts import Hardware, Truth

STATUSES = ("completed", "aborted", "failed")  # "running" only in the record of a live run
HEADER_KEYS = ("procedure", "status", "reason", "backend", "started_at", "duration_s", "imu")


def imu_group(rate_hz: float, samples: int, health: ImuHealth | None) -> dict:
    """The ``imu`` health group."""
    h = health or ImuHealth()
    rate = float(rate_hz)
    return {"rate_hz": int(rate) if rate.is_integer() else rate, "samples": int(samples),
            "crc_errors": int(h.crc_errors), "lost_samples": int(h.lost_samples),
            "invalid_samples": int(h.invalid_samples), "duplicates": int(h.duplicates)}


def build_result(procedure: str, status: str, reason: str | None, backend: str,
                 duration_s: float, imu: dict, processing: dict | None = None,
                 truth: dict | None = None, extra: dict | None = None) -> dict:
    """Assemble result.json in the cli.md key order."""
    if status not in STATUSES:
        raise ValueError(f"status {status!r}: expected one of {STATUSES}")
    out: dict[str, Any] = {"procedure": procedure, "status": status, "reason": reason,
                           "backend": backend}
    if extra and extra.get("started_at"):
        out["started_at"] = extra["started_at"]
    out.update({"duration_s": float(duration_s), "imu": imu})
    for k, v in (processing or {}).items():
        if k not in HEADER_KEYS and v is not None:
            out[k] = v
    if truth:
        out["truth"] = truth
    for k, v in (extra or {}).items():
        out.setdefault(k, v)
    return out


TRUTH_BASIS_NOTE = ("sensor-error truth is the constant part of the simulated errors; "
                    "for a group whose estimate refers to the bias-instability "
                    "(Gauss-Markov) state at a time (its refers_to), the constant plus "
                    "the simulated state at that time, as basis says")
CONSTANT = "constant"
_INSTABILITY = re.compile(r"^constant \+ bias instability at ([0-9.eE+-]+) s$")


def instability_label(t_s: float) -> str:
    """refers_to of an estimate of the constant plus the bias-instability state at t_s."""
    return f"constant + bias instability at {t_s:g} s"


def instability_time(label: object) -> float | None:
    """The time of an ``instability_label``; None for "constant" or anything else."""
    m = _INSTABILITY.match(label) if isinstance(label, str) else None
    return float(m.group(1)) if m else None


def truth_groups(processing: dict, errors: dict, attitude_deg: dict | None,
                 basis: dict[str, dict[str, str]] | None = None,
                 at_instant: dict[str, dict] | None = None) -> dict:
    """True values for the keys the processing produced (sigma left out), and ``basis``.

    ``errors`` is ``ImuErrors.to_dict()`` of the world: its constant errors.
    ``at_instant[group][key]`` replaces them where the estimate refers to the
    bias-instability state at a time, ``basis[group][key]`` (an ``instability_label``)
    saying which. ``truth.basis.<group>`` is "constant", or per key when some are not.
    ``attitude_deg``: the true heading/pitch/roll at the instant."""
    attitude = {f"{k}_deg": v for k, v in (attitude_deg or {}).items()}
    truth: dict[str, dict] = {}
    for group in ("calibration", "alignment"):
        produced = processing.get(group)
        if not isinstance(produced, dict):
            continue
        keys = {}
        source = {**errors, **((at_instant or {}).get(group) or {})}
        for key in produced:
            if key == "sigma":
                continue
            if key in source:
                keys[key] = source[key]
            elif key in attitude:
                keys[key] = attitude[key]
        if keys:
            truth[group] = keys
    if truth:
        out_basis: dict[str, Any] = {}
        for group, keys in truth.items():
            own = (basis or {}).get(group) or {}
            out_basis[group] = {k: own.get(k, CONSTANT) for k in keys} \
                if any(k in keys for k in own) else CONSTANT
        out_basis["note"] = TRUTH_BASIS_NOTE
        truth["basis"] = out_basis
    return truth


def _clean(v: Any) -> Any:
    """JSON-safe: numpy to Python, NaN/inf to null."""
    if isinstance(v, dict):
        return {str(k): _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    if isinstance(v, np.ndarray):
        return _clean(v.tolist())
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def write_result(out_dir: str | FsPath, result: dict) -> FsPath:
    """Write result.json atomically (a reader, a kill or a power loss never leaves half
    a file)."""
    path = FsPath(out_dir) / "result.json"
    tmp = path.with_suffix(".json.tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(json.dumps(_clean(result), indent=2) + "\n")
        f.flush()
        os.fsync(f.fileno())  # on disk before it replaces the record (power loss)
    os.replace(tmp, path)
    return path


def read_result(out_dir: str | FsPath) -> dict:
    return json.loads((FsPath(out_dir) / "result.json").read_text(encoding="utf-8"))


def run_truth(hw: Hardware, processing: dict, t_s: float,
              known: Truth | None = None) -> dict:
    """True values from the world for the groups the processing produced, at t_s.

    The alignment chains report the attitude of the sensor block (C_r^n) at the end of
    the data, so the truth is C_r^n at that IMU time; heading on the chain's branch. A
    key whose estimate refers to the bias-instability state at a time (its group's
    refers_to) gets the world's state at that time added to the constant."""
    from bench.nav.attitude import euler_from_dcm

    assert hw.world is not None  # simulated runs only
    errors = hw.world.settings.errors.to_dict()
    at_instant: dict[str, dict] = {}  # per group: the truth of the keys at their instants
    basis: dict[str, dict[str, str]] = {}
    for group in ("calibration", "alignment"):
        refers = (processing.get(group) or {}).get("refers_to") or {}
        for key, label in refers.items():
            t_ref = instability_time(label)
            state = hw.bias_instability_at_imu_time(t_ref) if t_ref is not None else None
            part = None if state is None else \
                {"gyro_drift_deg_h": state[0], "accel_bias_ug": state[1]}.get(key)
            if part is not None and key in errors:
                at_instant.setdefault(group, {})[key] = {
                    c: v + float(part[i]) for i, (c, v) in enumerate(errors[key].items())}
                basis.setdefault(group, {})[key] = label
    attitude = None
    tr = known if known is not None else hw.truth_at_imu_time(t_s)
    if tr is not None:
        h, p, r = (math.degrees(a) for a in euler_from_dcm(tr["c_rn"]))
        est = (processing.get("alignment") or {}).get("heading_deg")
        if isinstance(est, (int, float)):
            h = est + ((h - est + 180.0) % 360.0 - 180.0)
        attitude = {"heading": h, "pitch": p, "roll": r}
    return truth_groups(processing, errors, attitude, basis, at_instant)

"""The campaign table: one row per case, every figure of its result.json as a column.

Columns, in order: ``case_id``, ``seed``, every override (named by its key,
``site.latitude_deg``), ``status``, ``reason``, ``wall_s``, ``exit_code``, ``cpu_s`` (the
case's CPU time on its worker), then the figures. The estimated groups are folded with
their truth and 1-sigma:
``calibration.<group>.<component>.{estimate,truth,residual,sigma}`` and
``alignment.<angle>_deg.{estimate,truth,residual,sigma}`` (all in the key's unit; the
result's ``sigma.heading_arcsec`` becomes degrees there), residual = estimate - truth.
Every other number is its dotted path (``navigation.max_abs_velocity_error_mps.north``,
``improvement.east``; a compare leg's under its leg name). Lists (histories) are left out.
"""

from __future__ import annotations

import json
import os
from pathlib import Path as FsPath
from typing import Any

from bench.errors import ConfigError

ARCSEC_PER_DEG = 3600.0
ANGLES = ("heading", "pitch", "roll")
FIXED = ("case_id", "seed")
AFTER_OVERRIDES = ("status", "reason", "wall_s", "exit_code", "cpu_s")
PARQUET = "cases.parquet"


def _fold(est: dict, truth: dict, sigma: dict, prefix: str, out: dict) -> None:
    """Estimates of one group family with their truth, residual and sigma."""
    for name, value in est.items():
        if name == "sigma":
            continue
        if isinstance(value, dict):
            t, s = truth.get(name) or {}, sigma.get(name) or {}
            for comp, x in value.items():
                if isinstance(x, (int, float)) and not isinstance(x, bool):
                    _cell(out, f"{prefix}.{name}.{comp}", x, t.get(comp), s.get(comp))
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            angle = name[:-4] if name.endswith("_deg") else None
            if angle in ANGLES:
                sg = sigma.get(f"{angle}_arcsec")
                sg = sg / ARCSEC_PER_DEG if isinstance(sg, (int, float)) else None
                t = truth.get(name)
                if isinstance(t, (int, float)):  # heading on the estimate's branch
                    t = value + ((t - value + 180.0) % 360.0 - 180.0) if angle == "heading" \
                        else t
                _cell(out, f"{prefix}.{name}", value, t, sg)
            else:
                out[f"{prefix}.{name}"] = float(value)
        elif isinstance(value, (str, bool)) or value is None:
            out[f"{prefix}.{name}"] = value


def _cell(out: dict, key: str, est: float, truth: Any, sigma: Any) -> None:
    ok_t = isinstance(truth, (int, float)) and not isinstance(truth, bool)
    out[f"{key}.estimate"] = float(est)
    out[f"{key}.truth"] = float(truth) if ok_t else None
    out[f"{key}.residual"] = float(est - truth) if ok_t else None
    out[f"{key}.sigma"] = float(sigma) if isinstance(sigma, (int, float)) else None


def _plain(d: Any, prefix: str, out: dict) -> None:
    if isinstance(d, dict):
        for k, v in d.items():
            _plain(v, f"{prefix}.{k}" if prefix else k, out)
    elif isinstance(d, bool) or isinstance(d, str) or d is None:
        out[prefix] = d
    elif isinstance(d, (int, float)):
        out[prefix] = d
    # lists (histories, stop failures) are not figures of a row


def flatten_result(result: dict, prefix: str = "") -> dict[str, Any]:
    """Every figure of one result.json (a compare's legs under their names)."""
    out: dict[str, Any] = {}
    p = f"{prefix}." if prefix else ""
    truth = result.get("truth") or {}
    for key, value in result.items():
        if key in ("status", "reason") and not prefix:
            continue  # the case's own columns
        if key in ("calibration", "alignment") and isinstance(value, dict):
            _fold(value, truth.get(key) or {}, value.get("sigma") or {}, p + key, out)
        elif key == "truth" and isinstance(value, dict):
            rest = {k: v for k, v in value.items() if k not in ("calibration", "alignment")}
            _plain(rest, p + "truth", out)
        elif isinstance(value, dict) and "procedure" in value:  # a compare leg
            out.update(flatten_result(value, p + key))
        else:
            _plain(value, p + key, out)
    return out


def case_row(case: dict, result: dict) -> dict[str, Any]:
    """One row: the case's own columns, then the result's figures."""
    row: dict[str, Any] = {"case_id": case["case_id"], "seed": case["seed"]}
    row.update({k: _scalar(v) for k, v in case["overrides"].items()})
    row.update({"status": result.get("status", "failed"), "reason": result.get("reason"),
                "wall_s": float(case.get("wall_s", 0.0)),
                "exit_code": int(case.get("exit_code", 1)), "cpu_s": case.get("cpu_s")})
    for k, v in flatten_result(result).items():
        row.setdefault(k, v)
    return row


def _scalar(v: Any) -> Any:
    return json.dumps(v) if isinstance(v, (list, dict)) else v


def _arrow_type(values: list) -> Any:
    import pyarrow as pa

    present = [v for v in values if v is not None]
    if present and all(isinstance(v, bool) for v in present):
        return pa.bool_()
    if present and all(isinstance(v, int) and not isinstance(v, bool) for v in present):
        return pa.int64()
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present):
        return pa.float64()  # numbers, and a column with no value at all
    return pa.string()


def write_table(path: FsPath, rows: list[dict], override_keys: list[str]) -> None:
    """Write ``rows`` as Parquet at ``path`` (atomically: a kill leaves the old table)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    figure_keys: list[str] = []
    seen = set(FIXED) | set(override_keys) | set(AFTER_OVERRIDES)
    for row in rows:
        for k in row:
            if k not in seen:
                seen.add(k)
                figure_keys.append(k)
    columns = [*FIXED, *override_keys, *AFTER_OVERRIDES, *figure_keys]
    arrays, fields = [], []
    fixed_types = {"case_id": pa.string(), "seed": pa.int64(), "status": pa.string(),
                   "reason": pa.string(), "wall_s": pa.float64(), "exit_code": pa.int64(),
                   "cpu_s": pa.float64()}
    for name in columns:
        values = [row.get(name) for row in rows]
        typ = fixed_types.get(name) or _arrow_type(values)
        if typ == pa.string():
            values = [None if v is None else v if isinstance(v, str) else json.dumps(v)
                      for v in values]
        arrays.append(pa.array(values, type=typ))
        fields.append(pa.field(name, typ))
    table = pa.Table.from_arrays(arrays, schema=pa.schema(fields))
    tmp = path.with_suffix(".parquet.tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)


CASE_COLUMNS = ("case_id", "seed", "status")  # the columns every campaign table has


def read_table(path: FsPath) -> Any:
    """The campaign table as a pyarrow Table; a file that is not one (not Parquet, or
    without the case columns): ConfigError naming it (exit 2)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    expected = "expected the Parquet table `bench campaign run` writes"
    try:
        table = pq.read_table(path)
    except (pa.ArrowException, OSError) as exc:
        text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        # pyarrow names the file again: "Could not open Parquet input source '<path>': "
        reason = text.split("': ", 1)[1] if text.startswith("Could not open") and \
            "': " in text else text
        reason = reason.split(". ")[0].rstrip(".")
        raise ConfigError(f"{path}: not a readable Parquet file ({reason}); "
                          f"{expected}") from None
    missing = [c for c in CASE_COLUMNS if c not in table.schema.names]
    if missing or table.schema.names.index("seed") > table.schema.names.index("status"):
        raise ConfigError(f"{path}: a Parquet file without the campaign's case columns "
                          f"({', '.join(missing) or 'seed before status'}); {expected}")
    return table

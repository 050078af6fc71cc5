"""Replaying a recorded run: its processing re-run from ``raw/`` and ``config.toml`` alone.

The recorded IMU is read through the same decoder as the live run, and the procedure's
chain is fed exactly the samples the runner fed it (those inside the path), so the
processing figures are the same, bit for bit, when nothing changed. The procedure is
named in ``raw/meta.json`` (a recording of an older bench: in result.json).

The status says how the recorded run ended: ``completed`` when the recording covers the
path and the run wrote its result; ``aborted`` when it ended early, or ended without a
result at all (killed: result.json still says ``running``, or is missing); ``failed``
when the processing cannot compute from what is there, with the reason. Truth (sim
runs) and the start time are carried over from the original result.
"""

from __future__ import annotations

import json
from pathlib import Path as FsPath
from typing import Any

from bench.errors import EXIT_OK, ConfigError, exit_code_of
from drivers.imu.base import Imu

_TOL_S = 1e-9


def replay_chain(imu: Imu, chain: Any, duration_s: float) -> tuple[int, float]:
    """Feed a recorded IMU to a chain as the runner did (samples inside the path only);
    return (samples fed, last IMU time)."""
    samples, t_s = 0, 0.0
    for batch in imu.batches(timeout_s=0.5):
        t_s = float(batch.time_s[-1])
        keep = batch.time_s <= duration_s + _TOL_S
        fed = batch if keep.all() else batch.select(keep)
        if len(fed):
            chain.feed(fed)
            samples += len(fed)
    return samples, t_s


def _read_json(path: FsPath) -> dict:
    """A JSON object file of a recorded run; ConfigError (exit 2) naming it if garbled."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"{path}: garbled ({exc}); expected the JSON a bench run "
                          f"writes") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: garbled (a JSON {type(data).__name__}); expected the "
                          f"JSON object a bench run writes")
    return data


def check_run_dir(run_dir: FsPath) -> tuple[dict, dict]:
    """(original result or {}, raw/meta.json) of a recorded run; ConfigError (exit 2)
    naming what is missing, garbled or empty."""
    from bench.run_record import check_config_file

    cfg_path, raw_dir = run_dir / "config.toml", run_dir / "raw"
    if not run_dir.is_dir():
        raise ConfigError(f"{run_dir}: not a directory; expected the output directory of "
                          f"a bench run")
    if not cfg_path.is_file() or not raw_dir.is_dir():
        raise ConfigError(f"{run_dir} is not a recorded run: expected config.toml and raw/ "
                          f"in it")
    check_config_file(cfg_path, what="recorded config")
    if not cfg_path.read_text(encoding="utf-8").strip():
        raise ConfigError(f"{cfg_path}: empty; expected the resolved configuration the "
                          f"run wrote")
    meta_path = raw_dir / "meta.json"
    meta = _read_json(meta_path) if meta_path.is_file() else {}
    res_path = run_dir / "result.json"
    original = _read_json(res_path) if res_path.is_file() else {}
    return original, meta


def check_replay_out(run_dir: FsPath, out_dir: FsPath) -> None:
    """The replay's output: not the recorded run itself, and new or empty (exit 2)."""
    from bench.run_record import check_out_dir

    if out_dir.resolve() == run_dir.resolve():
        raise ConfigError(f"--out {out_dir}: the recorded run's own directory; expected a "
                          f"new or empty directory for the replay")
    check_out_dir(out_dir)


def _status(original: dict, t_s: float, duration_s: float) -> tuple[str, str | None]:
    """How the recorded run ended, from its recording and its result."""
    before = original.get("status")
    if before in (None, "running"):
        return "aborted", (f"the run ended without a result (killed?) at IMU time "
                           f"{t_s:.3f} s")
    if t_s >= duration_s - _TOL_S and before == "completed":
        return "completed", None
    status = before if before in ("aborted", "failed") else "aborted"
    return status, (f"recording ends at IMU time {t_s:.3f} s, before the path's end "
                    f"{duration_s:g} s (original: {original.get('reason')})")


def replay(run_dir: FsPath, out_dir: FsPath) -> tuple[int, dict]:
    """Replay ``run_dir`` into ``out_dir``; return (exit code, the new result): 0 when the
    processing gave its figures, else the code of what stopped it."""
    from bench import pathfile, settings
    from bench.result import build_result, imu_group, write_result
    from bench.run_record import write_atomic
    from drivers.imu.replay import ReplayImu
    from procedures import registry

    run_dir, out_dir = FsPath(run_dir), FsPath(out_dir)
    original, meta = check_run_dir(run_dir)
    check_replay_out(run_dir, out_dir)
    procedure = meta.get("procedure") or original.get("procedure")
    if procedure is None:
        raise ConfigError(f"{run_dir}: neither raw/meta.json nor result.json names the "
                          f"procedure")
    module = registry.get(procedure)
    # as recorded, nothing added; a path file: the copy the run kept
    cfg = pathfile.recorded(settings.load_recorded(run_dir / "config.toml"), procedure,
                            run_dir)
    path = module.build_path(cfg)
    chain = module.make_chain(cfg)
    imu = ReplayImu(run_dir / "raw")
    samples, t_s = 0, 0.0
    if imu.recorded:
        with imu:
            samples, t_s = replay_chain(imu, chain, path.duration_s)
    health, rate_hz = imu.health, float(imu.rate_hz)
    status, reason = _status(original, t_s, path.duration_s)
    code, processing = EXIT_OK, {}
    try:
        processing = dict(chain.result())
    except Exception as exc:  # noqa: BLE001 - the data's faults only; a bug raises on
        fault = exit_code_of(exc)
        if fault is None:
            raise
        code = fault
        if original.get("status") in (None, "running"):
            reason = f"{reason}; no figures: {exc}"
        else:
            status, reason = "failed", f"{exc} (recording ends at IMU time {t_s:.3f} s)"
    out_dir.mkdir(parents=True, exist_ok=True)
    write_atomic(out_dir / "config.toml", settings.dumps(cfg))
    pathfile.keep_copy(cfg, procedure, out_dir)
    extra = {"replay_of": str(run_dir)}
    if original.get("started_at"):
        extra["started_at"] = original["started_at"]
    result = build_result(procedure, status, reason, original.get("backend", "hardware"),
                          min(t_s, path.duration_s), imu_group(rate_hz, samples, health),
                          processing, original.get("truth"), extra)
    write_result(out_dir, result)
    if processing:
        from bench.run_report import write_run_report

        write_run_report(out_dir, result, chain, path)
    else:
        from bench.run_report import write_tables_only

        write_tables_only(out_dir, result)
    return code, result

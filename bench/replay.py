"""Replaying a recorded run: its processing re-run from ``raw/`` and ``config.toml`` alone.

The recorded IMU is read through the same decoder as the live run, and the procedure's
chain is fed exactly the samples the runner fed it (those inside the path), so the
processing figures are the same, bit for bit, when nothing changed. Status and reason
say how the recording ended; truth (sim runs) is carried over from the original result.
"""

from __future__ import annotations

from pathlib import Path as FsPath
from typing import Any

from drivers.imu.base import Imu


def replay_chain(imu: Imu, chain: Any, duration_s: float) -> tuple[int, float]:
    """Feed a recorded IMU to a chain as the runner did (samples inside the path only);
    return (samples fed, last IMU time)."""
    samples, t_s = 0, 0.0
    for batch in imu.batches(timeout_s=0.5):
        t_s = float(batch.time_s[-1])
        keep = batch.time_s <= duration_s + 1e-9
        fed = batch if keep.all() else batch.select(keep)
        if len(fed):
            chain.feed(fed)
            samples += len(fed)
    return samples, t_s


def replay(run_dir: FsPath, out_dir: FsPath) -> dict:
    """Replay ``run_dir`` into ``out_dir``; return the new result."""
    from bench import config
    from bench.errors import ConfigError
    from bench.result import build_result, imu_group, read_result, write_result
    from drivers.imu.replay import ReplayImu
    from procedures import registry

    run_dir = FsPath(run_dir)
    cfg_path = run_dir / "config.toml"
    raw_dir = run_dir / "raw"
    if not cfg_path.is_file() or not raw_dir.is_dir():
        raise ConfigError(f"{run_dir} is not a recorded run: expected config.toml and raw/ "
                          f"in it")
    original = read_result(run_dir) if (run_dir / "result.json").is_file() else {}
    procedure = original.get("procedure")
    cfg = config.load_config(cfg_path, sim=True)  # scenario keys are known keys
    if procedure is None:
        raise ConfigError(f"{run_dir}/result.json is missing: cannot tell the procedure")
    module = registry.get(procedure)
    path = module.build_path(cfg)
    chain = module.make_chain(cfg)
    imu = ReplayImu(raw_dir)
    with imu:
        samples, t_s = replay_chain(imu, chain, path.duration_s)
        health = imu.health
        rate_hz = float(imu.rate_hz)
    processing = dict(chain.result())
    if t_s >= path.duration_s - 1e-9:
        status, reason = "completed", None
    else:
        status = original.get("status", "aborted")
        status = status if status in ("aborted", "failed") else "aborted"
        reason = (f"recording ends at IMU time {t_s:.3f} s, before the path's end "
                  f"{path.duration_s:g} s (original: {original.get('reason')})")
    out_dir = FsPath(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    config.write_config(cfg, out_dir / "config.toml")
    result = build_result(procedure, status, reason, original.get("backend", "hardware"),
                          min(t_s, path.duration_s), imu_group(rate_hz, samples, health),
                          processing, original.get("truth"),
                          {"replay_of": str(run_dir)})
    write_result(out_dir, result)
    try:
        from bench.report import write_report

        write_report(out_dir, result, chain.history() or None, path=path)
    except Exception as exc:  # noqa: BLE001 - the report never changes the result
        print(f"bench: report.md not written: {exc}")
    return result

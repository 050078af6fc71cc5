"""Runs the tests record once and then process again (shared by the replay tests), and
a recorded run's directory as the commands that read one are refused over."""

from __future__ import annotations

from pathlib import Path

import pytest


def wire_spin_check(tmp_path_factory: pytest.TempPathFactory, seed: int) -> tuple[Path, dict]:
    """An in-process simulated spin-check recorded through the wire: (run dir, result)."""
    from bench.session import run_session

    d = tmp_path_factory.mktemp("wire") / "spin"
    code, res = run_session("spin-check", d, sets=["sim.transport=wire"], seed=seed, sim=True,
                            quiet=True)
    assert code == 0, res
    return d, res


def recorded_dir(tmp_path: Path) -> Path:
    """A recorded run's directory as a run killed before its IMU streamed leaves it: an
    empty imu.bin and table.log, result.json still ``running`` (it exports and replays as
    no samples; no IMU data needed to be refused)."""
    import json

    from bench import settings

    run = tmp_path / "recorded"
    (run / "raw").mkdir(parents=True)
    settings.write_config(settings.load_config(sim=True), run / "config.toml")
    (run / "raw" / "meta.json").write_text(json.dumps(
        {"procedure": "spin-check", "protocol": "kvh1750", "rate_hz": 200}))
    (run / "raw" / "imu.bin").write_bytes(b"")
    (run / "raw" / "table.log").write_bytes(b"")
    (run / "result.json").write_text(json.dumps({"procedure": "spin-check",
                                                 "status": "running"}))
    return run

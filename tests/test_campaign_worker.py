"""One campaign case in-process (bench/campaign/worker.py): a case is a ``bench run`` with
the case's seed and settings, and every way it ends comes back as a value."""

from __future__ import annotations

import json

from _short_selfcal import SHORT_SELFCAL_SETS

from bench.campaign.worker import run_case
from bench.session import run_session
from bench.settings import load_recorded


def test_a_case_runs_with_its_seed_and_keeps_its_run_directory_when_asked(tmp_path):
    out = run_case("spin-check", "c7", 5, ["sim.transport=direct"], str(tmp_path),
                   keep_raw=True)
    assert out["case_id"] == "c7" and out["exit_code"] == 0
    assert out["result"]["status"] == "completed"
    assert out["wall_s"] > 0.0 and out["cpu_s"] > 0.0
    run_dir = tmp_path / "cases" / "c7" / "run"
    recorded = load_recorded(run_dir / "config.toml").settings
    assert recorded.sim.seed == 5 and recorded.sim.transport == "direct"
    assert json.loads((run_dir / "result.json").read_text()) == out["result"]


def test_a_case_that_cannot_run_comes_back_as_a_failed_value_and_leaves_nothing(tmp_path):
    # (a campaign validates its cases first; a case refused here anyway is not raised)
    out = run_case("spin-check", "c8", 1, ["sim.transport=bogus"], str(tmp_path),
                   keep_raw=False)
    assert out["exit_code"] == 2 and out["result"]["status"] == "failed"  # a usage error
    assert "sim.transport" in out["result"]["reason"]
    assert "internal error" not in out["result"]["reason"]
    assert not (tmp_path / "cases").exists()  # without keep_raw the run dir is temporary


def _without_start_time(result: dict) -> dict:
    return {k: v for k, v in result.items() if k != "started_at"}


def test_a_case_nobody_keeps_gives_the_full_runs_result_without_recording_or_figures(
        tmp_path):
    """A case whose directory is removed writes neither the Rerun recording nor the
    figures: its result.json is the full run's, key for key, and report.md keeps its
    tables."""
    sets = ["sim.transport=direct", "sim.scenario=realistic", *SHORT_SELFCAL_SETS]
    code, full = run_session("self-calibration", tmp_path / "full", sets=sets, seed=3,
                             sim=True, quiet=True)
    code_only, only = run_session("self-calibration", tmp_path / "only", sets=sets, seed=3,
                                  sim=True, quiet=True, result_only=True)
    assert code == code_only == 0 and full["status"] == "completed"
    assert _without_start_time(only) == _without_start_time(full)
    assert (tmp_path / "full" / "recording.rrd").is_file()
    assert sorted(p.name for p in (tmp_path / "full").glob("*.png"))
    assert not (tmp_path / "only" / "recording.rrd").exists()
    assert not list((tmp_path / "only").glob("*.png"))
    report = (tmp_path / "only" / "report.md").read_text()
    assert "gyro" in report.lower() and "![" not in report
    case = run_case("self-calibration", "c9", 3, sets, str(tmp_path / "campaign"),
                    keep_raw=False)
    assert _without_start_time(case["result"]) == _without_start_time(full)


def test_a_workers_start_removes_the_case_directories_of_dead_workers_only(tmp_path):
    import os
    import subprocess
    import sys
    import time
    from pathlib import Path

    from bench.campaign.worker import CASE_DIR_PREFIX, sweep_dead_case_dirs

    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()  # a pid that ran a worker once and is no longer alive
    dead = tmp_path / f"{CASE_DIR_PREFIX}{gone.pid}-seed-0001-abc"
    ended = subprocess.Popen([sys.executable, "-c", "pass"])  # ends, not reaped yet
    stat = Path(f"/proc/{ended.pid}/stat")
    deadline = time.monotonic() + 30
    while stat.read_text().rsplit(")", 1)[1].split()[0] != "Z":
        assert time.monotonic() < deadline
        time.sleep(0.01)
    zombie = tmp_path / f"{CASE_DIR_PREFIX}{ended.pid}-seed-0004-jkl"
    own = tmp_path / f"{CASE_DIR_PREFIX}{os.getpid()}-seed-0002-def"
    parent = tmp_path / f"{CASE_DIR_PREFIX}{os.getppid()}-seed-0003-ghi"
    other = tmp_path / "bench-warm-xyz"
    for d in (dead, zombie, own, parent, other):
        (d / "raw").mkdir(parents=True)
        (d / "result.json").write_text("{}")
    assert sweep_dead_case_dirs(str(tmp_path)) == 2
    ended.wait()
    assert not dead.exists() and not zombie.exists()
    assert own.exists() and parent.exists() and other.exists()

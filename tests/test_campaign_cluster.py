"""Campaigns on a real Dask LocalCluster (worker processes): a completed case beside a
failed one, the table, and resuming after kill -9."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from bench.cli import main

pytestmark = pytest.mark.slow

DRILL = """procedure = "spin-check"
seeds = { first = 1, count = 2 }
[set]
"sim.transport" = "wire"
[grid]
"sim.faults.interlock_trip_at_s" = [-1.0, 4.0]
"""


def test_four_cases_on_a_local_cluster_a_fault_drill_fails_and_the_others_go_on(
        tmp_path, capsys) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    spec = tmp_path / "drill.toml"
    spec.write_text(DRILL)
    out = tmp_path / "c"
    code = main(["campaign", "run", str(spec), "--out", str(out), "--workers", "2"])
    err = capsys.readouterr().err
    assert code == 4  # the most severe of the failed cases: a hardware fault
    assert "campaign: 4/4 done, 2 failed, 0 running" in err
    t = pq.read_table(out / "cases.parquet")
    assert t.num_rows == 4
    assert t.schema.names[:7] == ["case_id", "seed", "sim.transport",
                                  "sim.faults.interlock_trip_at_s", "status", "reason",
                                  "wall_s"]
    assert t.schema.field("seed").type == pa.int64()
    rows = {r["case_id"]: r for r in t.to_pylist()}
    for seed in (1, 2):
        ok = rows[f"interlock_trip_at_s--1_seed-{seed:04d}"]
        bad = rows[f"interlock_trip_at_s-4_seed-{seed:04d}"]
        assert ok["status"] == "completed" and ok["exit_code"] == 0
        # the gyros saw the gimbal's rotation (the Earth rate adds ~0.05 deg in 11 s)
        assert ok["spin_check.max_abs_difference_deg"] < 0.2
        assert ok["imu.samples"] == 2200 and ok["wall_s"] > 0
        assert bad["status"] == "failed" and bad["exit_code"] == 4
        assert "interlock" in bad["reason"]
        res = json.loads((out / "cases" / bad["case_id"] / "result.json").read_text())
        assert res["status"] == "failed" and "interlock" in res["reason"]
    assert not any((out / "cases").glob("*/run"))  # keep_raw = false: results only


RESUME = """procedure = "spin-check"
seeds = { first = 1, count = 4 }
"""


def _finished(out) -> list:
    return sorted(p.parent.name for p in (out / "cases").glob("*/case.json")) \
        if (out / "cases").is_dir() else []


def test_a_kill_9_loses_at_most_the_cases_in_flight_and_a_rerun_finishes(tmp_path) -> None:
    spec = tmp_path / "spin.toml"
    spec.write_text(RESUME)
    out = tmp_path / "c"
    cmd = [sys.executable, "-m", "bench", "campaign", "run", str(spec), "--out", str(out),
           "--workers", "1"]
    tmp = tmp_path / "tmp"  # the workers' temporary directory
    tmp.mkdir()
    env = dict(os.environ, TMPDIR=str(tmp))
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True, env=env)
    deadline = time.monotonic() + 240
    while not _finished(out) and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)  # the campaign, its scheduler and its workers
    proc.wait()
    before = {c: (out / "cases" / c / "case.json").read_bytes() for c in _finished(out)}
    assert 1 <= len(before) < 4
    for c in before:  # what was recorded is whole
        assert json.loads((out / "cases" / c / "result.json").read_text())["status"] == \
            "completed"
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
    assert run.returncode == 0, run.stderr
    # the temporary run directory of a case in flight at the kill: swept by the new worker
    assert not list(tmp.glob("bench-case-*"))
    assert f"{len(before)} of 4 cases already finished" in run.stderr
    assert f"({4 - len(before)} run now)" in run.stdout
    assert len(_finished(out)) == 4
    for c, data in before.items():  # not run again
        assert (out / "cases" / c / "case.json").read_bytes() == data
    import pyarrow.parquet as pq

    t = pq.read_table(out / "cases.parquet")
    assert sorted(t.column("seed").to_pylist()) == [1, 2, 3, 4]
    assert set(t.column("status").to_pylist()) == {"completed"}


def test_a_worker_past_its_memory_limit_is_replaced_and_every_case_completes(
        tmp_path, capsys) -> None:
    # worker_memory_mb = 1: every worker is past it after its first case
    spec = tmp_path / "recycle.toml"
    spec.write_text('procedure = "spin-check"\nseeds = { first = 1, count = 2 }\n'
                    "worker_memory_mb = 1\n")
    out = tmp_path / "c"
    code = main(["campaign", "run", str(spec), "--out", str(out), "--workers", "1"])
    err = capsys.readouterr().err
    assert code == 0, err
    assert "campaign: 2/2 done, 0 failed, 0 running" in err
    restarts = [line for line in err.splitlines() if " restarted at " in line]
    assert restarts, err
    assert all("(worker_memory_mb = 1)" in line for line in restarts)
    assert len({line.split()[2] for line in restarts}) == len(restarts)  # a new one each time
    # after the first case only: with no case left for it, a worker is not restarted
    assert len(restarts) == 1, restarts
    # a worker restarted again within the cluster's lost-worker timeout keeps its nanny
    # (the campaign's cluster settings, set in this process by the run above)
    import dask

    assert dask.config.get("distributed.deploy.lost-worker-timeout") == "1h"

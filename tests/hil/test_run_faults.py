"""Faults through the wire on simulated hardware, via the CLI: SIGINT, kill -9, IMU
silence, table no-reply, interlock trip. Each uses the short spin-check procedure."""

from __future__ import annotations

import json
import os
import random
import re
import signal
import subprocess
import sys
import time

import _forked
import pytest

pytestmark = pytest.mark.slow  # end-to-end procedure runs: the full tier

SPIN = ["--set", "procedure.spin-check.repeats=4"]  # 1 + 8 x (4 s + 1 s) = 41 s of path


def start(out, *args: str) -> subprocess.Popen:
    return _forked.Popen([sys.executable, "-m", "bench", "run", "spin-check", "--sim",
                          "--out", str(out), "-q", *SPIN, *args],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def run(out, *args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    p = start(out, *args)
    stdout, stderr = p.communicate(timeout=timeout)
    return subprocess.CompletedProcess(p.args, p.returncode, stdout, stderr)


def wait_for_stream(out, timeout_s: float = 30.0) -> float:
    """Wall time when the IMU bytes start arriving in raw/imu.bin."""
    f = out / "raw" / "imu.bin"
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if f.exists() and f.stat().st_size > 0:
            return time.monotonic()
        time.sleep(0.005)
    raise AssertionError("no IMU data recorded")


def table_log(out) -> list[tuple[float, str, str]]:
    rows = []
    for line in (out / "raw" / "table.log").read_text().splitlines():
        stamp, _, rest = line.partition(" ")
        sent, _, reply = rest.partition(" -> ")
        rows.append((float(stamp), sent, reply))
    return rows


def result(out) -> dict:
    return json.loads((out / "result.json").read_text())


def test_sigint_at_a_random_moment_stops_both_axes_and_replays(tmp_path):
    out = tmp_path / "run"
    p = start(out, "--speed", "4")
    wait_for_stream(out)
    time.sleep(random.uniform(0.3, 2.5))  # 1.2 to 10 s of IMU time: dwell or mid-turn
    p.send_signal(signal.SIGINT)
    _, stderr = p.communicate(timeout=30)
    assert p.returncode == 3, stderr
    res = result(out)
    assert res["status"] == "aborted"
    t_abort = float(re.search(r"SIGINT at IMU time ([\d.]+) s", res["reason"]).group(1))
    stops = [(t, s) for t, s, _ in table_log(out) if s.startswith(":stop")]
    assert sorted(s for _, s in stops) == [":stop 1", ":stop 2"]
    assert all(abs(t - t_abort) <= 0.1 for t, _ in stops)
    # replay processes the raw data up to the abort: the same samples, the same figures
    rep = tmp_path / "replay"
    r = _forked.run([sys.executable, "-m", "bench", "replay", str(out), "--out", str(rep)],
                    capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    again = result(rep)
    assert again["status"] == "aborted"
    assert again["imu"]["samples"] == res["imu"]["samples"] > 0
    assert again["spin_check"] == res["spin_check"]


def test_kill_9_leaves_raw_data_readable_up_to_the_last_second(tmp_path):
    from drivers.imu.replay import ReplayImu

    out = tmp_path / "run"
    speed = 4.0
    p = start(out, "--speed", str(speed))
    t0 = wait_for_stream(out)
    time.sleep(2.5)
    imu_time_at_kill = (time.monotonic() - t0) * speed
    os.kill(p.pid, signal.SIGKILL)
    p.communicate(timeout=10)
    last = 0.0
    with ReplayImu(out / "raw") as imu:
        for batch in imu.batches():
            last = float(batch.time_s[-1])
        assert imu.health.crc_errors == 0
    # the recorder flushes at least once a second (at --speed 4, 4 s of IMU time),
    # plus the emulator's backlog ahead of the reader
    assert last >= imu_time_at_kill - speed * 1.0 - 1.0, (last, imu_time_at_kill)


def test_imu_silence_exits_4_naming_imu_and_time(tmp_path):
    out = tmp_path / "run"
    p = run(out, "--set", "sim.faults.imu_silence_at_s=3", "--set",
            "sim.faults.imu_silence_s=3")
    assert p.returncode == 4, p.stderr
    m = re.search(r"IMU kvh1750 on (\S+) silent for more than 0.5 s at IMU time ([\d.]+) s",
                  p.stderr)
    assert m, p.stderr
    assert m.group(1).startswith("socket://127.0.0.1:")  # sim.imu_link: loopback TCP
    # the fault time is world time; the IMU stream started a little after the world
    assert 2.5 <= float(m.group(2)) <= 3.0 + 1e-9
    res = result(out)
    assert res["status"] == "failed" and "silent" in res["reason"]
    stops = [s for _, s, r in table_log(out) if s.startswith(":stop")]
    assert stops == [":stop 1", ":stop 2"]


@pytest.mark.parametrize("fault, axis_ok", [
    (["--set", "sim.faults.interlock_trip_at_s=7", "--set",
      "sim.faults.interlock_trip_axis=2"], 1),   # outer trips mid-turn (6 s to 10 s)
    (["--set", "sim.faults.table_no_reply_at_s=7"], None),
])
def test_table_faults_exit_4_and_the_other_axis_is_stopped(tmp_path, fault, axis_ok):
    out = tmp_path / "run"
    p = run(out, *fault)
    assert p.returncode == 4, p.stderr
    # one line for the fault, plus one logged line per axis that did not answer a stop
    assert "Traceback" not in p.stderr
    assert p.stderr.strip().splitlines()[-1].startswith("bench: spin-check failed")
    res = result(out)
    assert res["status"] == "failed"
    log = table_log(out)
    stops = [(s, r) for _, s, r in log if s.startswith(":stop")]
    # the runner tried to stop both axes, whichever failed
    assert [s for s, _ in stops] == [":stop 1", ":stop 2"]
    if axis_ok is not None:
        assert (f":stop {axis_ok}", "OK") in stops

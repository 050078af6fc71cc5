"""``bench run`` without ``--sim``: the lab's own path, against devices in another process.

``bench sim serve imu --pty --table tcp:127.0.0.1:0`` plays the bench hardware (kvh1750
frames on a pty, the scpi-table on loopback TCP, one simulated World behind both); the
bench knows only the two addresses in its config, exactly as with a real IMU and table.
No truth is available to the bench, so the result carries none.
"""

from __future__ import annotations

import functools
import json
import queue
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import _forked
import pytest
from _cli import one_line_error
from _short_selfcal import SHORT_SELFCAL_SETS

BENCH = [sys.executable, "-m", "bench"]

pytestmark = [pytest.mark.timeout(120), pytest.mark.slow]


def _serve(*extra: str) -> tuple[subprocess.Popen, str, str]:
    # real time, as a real IMU and table: the IMU does not wait for its reader
    proc = _forked.Popen(BENCH + ["sim", "serve", "imu", "--pty", "--speed", "1",
                                  "--table", "tcp:127.0.0.1:0", *extra],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines: queue.Queue[str] = queue.Queue()
    threading.Thread(target=lambda: [lines.put(x.strip()) for x in proc.stdout],
                     daemon=True).start()
    try:
        addresses = [lines.get(timeout=30.0), lines.get(timeout=30.0)]
    except queue.Empty:
        proc.kill()
        pytest.fail(f"bench sim serve printed no addresses: {proc.stderr.read()[-500:]}")
    lines = addresses
    assert lines[1].startswith("table socket://"), lines
    return proc, lines[0], lines[1].split()[1]


def _ends_with_the_stops_then_the_watchdog_disarmed(out: Path) -> None:
    """The last commands of the run's table log (the keepalive's ``:watchdog?`` aside):
    both axes stopped, then the host watchdog disarmed as the driver closed."""
    sent = [line.split(" -> ")[0].split(None, 1)[1]
            for line in (out / "raw" / "table.log").read_text().splitlines()]
    last = [c for c in sent if c != ":watchdog?"][-3:]
    assert sorted(last[:2]) == [":stop 1", ":stop 2"] and last[2] == ":watchdog 0", last
    assert sent[0] == ":watchdog 2"  # armed first (table.watchdog_s), before any motion


def _spin_check_on_served_hardware(out: Path, serve_args: list[str] = (),
                                   sets: list[str] = ()) -> subprocess.CompletedProcess:
    """``bench run spin-check`` (no --sim) on devices served by another process."""
    server, pty, table_url = _serve(*serve_args)
    # rests of 3 s: on hardware timing a loaded host starts a turn late (seen: 2 s), and
    # each turn is judged at the end of the rest after it
    args = ["--set", f"imu.port={pty}", "--set", f"table.port={table_url}",
            "--set", "procedure.spin-check.dwell_s=3"]
    for kv in sets:
        args += ["--set", kv]
    try:
        return _forked.run(BENCH + ["run", "spin-check", "-q", *args, "--out", str(out)],
                           capture_output=True, text=True, timeout=90)
    finally:
        server.terminate()
        server.communicate(timeout=10)


def test_bench_run_on_hardware_completes_stops_the_table_and_replays(tmp_path: Path):
    out = tmp_path / "run"
    p = _spin_check_on_served_hardware(out)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "Traceback" not in p.stderr
    res = json.loads((out / "result.json").read_text())
    assert res["status"] == "completed" and res["backend"] == "hardware"
    assert "truth" not in res  # the bench cannot know it on hardware
    imu = res["imu"]
    assert imu["samples"] == round(res["duration_s"] * 200) and imu["crc_errors"] == 0
    assert imu["lost_samples"] == 0
    # the gyros saw the table's rotation (spin-check's own acceptance)
    assert res["spin_check"]["max_abs_difference_deg"] < 0.1
    # every byte kept (the stream goes on past the path's end until the port closes),
    # and the last commands stop both axes
    assert (out / "raw" / "imu.bin").stat().st_size >= 36 * imu["samples"]
    _ends_with_the_stops_then_the_watchdog_disarmed(out)
    # the raw data replays to the same answer
    r = _forked.run(BENCH + ["replay", str(out), "--out", str(tmp_path / "replay")],
                    capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr[-2000:]
    again = json.loads((tmp_path / "replay" / "result.json").read_text())
    assert again["spin_check"] == res["spin_check"]


def test_bench_run_on_hardware_with_no_imu_there_is_one_line_and_exit_4(tmp_path: Path):
    p = _forked.run(BENCH + ["run", "spin-check", "-q", "--set", "imu.port=/dev/ttyNOPE9",
                             "--set", "table.port=socket://127.0.0.1:9", "--out",
                             str(tmp_path / "run")],
                    capture_output=True, text=True, timeout=60)
    assert p.returncode in (2, 4), p.stderr
    assert "Traceback" not in p.stderr
    assert "/dev/ttyNOPE9" in p.stderr and len(p.stderr.strip().splitlines()) == 1
    res = json.loads((tmp_path / "run" / "result.json").read_text())
    assert res["status"] == "failed" and "/dev/ttyNOPE9" in res["reason"]


def test_spin_check_catches_a_reversed_gyro_axis_and_stops_the_table(tmp_path: Path):
    # the simulated IMU reports its y axis reversed (a wiring fault): the inner turn
    # (about y) shows as -90 deg where the table turned +90: exit 4 naming the gyro axis
    out = tmp_path / "run"
    # (a loaded machine may stall the other process: a longer silence tolerated)
    p = _spin_check_on_served_hardware(out, ["--axes", "x-yz"], ["imu.silence_s=5"])
    assert p.returncode == 4, p.stderr[-2000:]
    assert "Traceback" not in p.stderr
    line = p.stderr.strip().splitlines()[-1]
    assert line.startswith("bench: spin-check failed: spin-check turn 1 (inner axis")
    assert re.search(r"gyro y saw -90\.\d+ deg", line), line
    assert re.search(r"difference -180\.\d+ deg", line), line
    res = json.loads((out / "result.json").read_text())
    assert res["status"] == "failed" and "gyro y" in res["reason"]
    assert res["spin_check"]["passed"] is False
    assert res["spin_check"]["turns"][0]["max_abs_difference_deg"] > 179.0
    _ends_with_the_stops_then_the_watchdog_disarmed(out)



def test_a_first_hardware_run_compiles_its_chain_before_the_devices_open(tmp_path: Path):
    """The first run of a procedure on hardware first runs it as a direct simulated run
    of the same settings, so that its chain's loops are compiled before any device opens
    (not in the middle of the path, while the IMU streams); then the marker holds. Here
    the IMU's port does not exist: the compile comes first, then the one-line error."""
    from bench import first_run

    first_run.marker("spin-check").unlink(missing_ok=True)
    run = _forked.run(BENCH + ["run", "spin-check", "--out", str(tmp_path / "run"),
                               "--set", "imu.port=/dev/no-such-imu"],
                      capture_output=True, text=True, timeout=90)
    lines = run.stderr.splitlines()
    assert run.returncode == 4, run.stderr[-800:]
    said = [i for i, x in enumerate(lines) if "compiling its chain before the devices" in x]
    port = [i for i, x in enumerate(lines) if "/dev/no-such-imu" in x]
    assert len(said) == 1 and port and said[0] < port[0], run.stderr[-800:]
    assert not any("compile run ended" in x for x in lines), run.stderr[-800:]
    assert first_run.chain_compiled("spin-check")


def _short_selfcal_on_served_hardware(out: Path) -> tuple[int, dict]:
    """The 216 s self-calibration in this process, on devices served 20 times faster
    than real time by another: (exit code, result)."""
    from bench.session import run_session

    server, pty, table_url = _serve("--speed", "20")
    try:
        return run_session("self-calibration", out, quiet=True, sets=[
            f"imu.port={pty}", f"table.port={table_url}", "imu.silence_s=5",
            *SHORT_SELFCAL_SETS])
    finally:
        server.terminate()
        server.communicate(timeout=10)


def test_the_runner_keeps_reading_while_the_chain_runs_its_reverse_pass_on_hardware(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """A stream that does not wait (hardware; served here 20 times faster than real
    time): when the coarse alignment ends, the chain runs its reverse and forward
    filter passes over the stored data in one step. Fed in the runner's thread, that
    step left it without a read (so without a command, a signal check or a stop) for the
    whole step; the chain now runs on its own thread and the reads go on meanwhile.
    Timed in this process on the wall clock: the step (on the chain's thread) and the
    runner's IMU reads; reads go on during the step (fed in the runner's thread there
    were none), whatever the host's load; the figures replay bit for bit."""
    import bench.runner as runner_module
    from bench.chain_worker import ChainWorker
    from bench.runner import Runner
    from procedures._chain import AlignmentChain

    steps: list[tuple[float, float]] = []  # (start, end) of the step
    reads: list[float] = []
    after_coarse, read = AlignmentChain._after_coarse, Runner._read

    def timed_after_coarse(self):
        t0 = time.perf_counter()
        after_coarse(self)
        steps.append((t0, time.perf_counter()))

    def timed_read(self, silence_s):
        batch = read(self, silence_s)
        reads.append(time.perf_counter())
        return batch

    monkeypatch.setattr(AlignmentChain, "_after_coarse", timed_after_coarse)
    monkeypatch.setattr(Runner, "_read", timed_read)
    # served 20x: the worker's 30 s backlog bound is 1.5 s of wall time here, which a
    # loaded host fills during the step (the runner then waits for the chain, as it
    # must: test_chain_worker tests that bound); this test is about the step alone
    monkeypatch.setattr(runner_module, "ChainWorker",
                        functools.partial(ChainWorker, max_backlog_s=300.0))
    out = tmp_path / "run"
    code, res = _short_selfcal_on_served_hardware(out)
    assert code == 0, res.get("reason")
    assert res["status"] == "completed" and res["imu"]["lost_samples"] == 0
    assert len(steps) == 1, steps
    start, end = steps[0]
    assert end - start > 0.05, steps  # the step is there, and heavy
    during = [t for t in reads if start < t < end]
    # reads spread over the step: in its first and its second half
    assert any(t < 0.5 * (start + end) for t in during) and \
        any(t > 0.5 * (start + end) for t in during), (len(during), end - start)
    r = _forked.run(BENCH + ["replay", str(out), "--out", str(tmp_path / "replay")],
                    capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr[-2000:]
    again = json.loads((tmp_path / "replay" / "result.json").read_text())
    assert (again["calibration"], again["alignment"]) == (res["calibration"],
                                                          res["alignment"])


def test_a_ctrl_c_while_the_chain_runs_its_reverse_pass_stops_the_table_at_once(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """SIGINT the moment the chain's heavy step starts (sent from that step, on the
    chain's thread): the runner, which goes on reading, stops both axes long before the
    step ends, and the run is ``aborted``. Timed in this process on the wall clock, from
    the signal to the first stop command the driver sends."""
    import os
    import signal

    from bench.runner import Runner
    from procedures._chain import AlignmentChain

    marks: dict[str, float] = {}
    after_coarse, stop_all = AlignmentChain._after_coarse, Runner.stop_all

    def signalled_after_coarse(self):
        marks["signal"] = time.perf_counter()
        os.kill(os.getpid(), signal.SIGINT)
        after_coarse(self)
        marks["step_end"] = time.perf_counter()

    def timed_stop_all(self):
        marks.setdefault("stop", time.perf_counter())
        return stop_all(self)

    monkeypatch.setattr(AlignmentChain, "_after_coarse", signalled_after_coarse)
    monkeypatch.setattr(Runner, "stop_all", timed_stop_all)
    out = tmp_path / "run"
    code, res = _short_selfcal_on_served_hardware(out)
    assert code == 3 and res["status"] == "aborted", res.get("reason")
    assert "SIGINT" in res["reason"]
    step_s = marks["step_end"] - marks["signal"]
    latency_s = marks["stop"] - marks["signal"]
    print(f"first stop {latency_s * 1e3:.1f} ms after the signal; the step {step_s:.3f} s")
    assert step_s > 0.05 and latency_s < 0.5 * step_s, (latency_s, step_s)
    stops = [line.split(" -> ")[0].split(None, 1)[1]
             for line in (out / "raw" / "table.log").read_text().splitlines()
             if ":stop" in line]
    assert sorted(stops) == [":stop 1", ":stop 2"]


def _inner_axis(table_url: str) -> dict:
    p = _forked.run(BENCH + ["table", "status", "--json", "--port", table_url,
                             "--timeout", "10"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr[-2000:]
    return json.loads(p.stdout)["axes"]["1"]


@pytest.mark.parametrize("watchdog_s", [1.0, 0.0])
def test_a_bench_killed_mid_turn_leaves_the_table_stopped_by_its_watchdog(
        tmp_path: Path, watchdog_s: float):
    """``kill -9`` of ``bench run`` while the table turns: no runner is left to stop it.
    With the host watchdog armed the table stops by itself (its connection closed: at
    once), at rest with fault 0x8130; with ``table.watchdog_s = 0`` the turn runs on."""
    server, pty, table_url = _serve()
    try:
        run = _forked.Popen(BENCH + [
            "run", "spin-check", "-q", "--set", f"imu.port={pty}",
            "--set", f"table.port={table_url}", "--set", f"table.watchdog_s={watchdog_s:g}",
            "--out", str(tmp_path / "run")], stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 60.0
        while _inner_axis(table_url)["state"] != "Moving":  # the first turn (360 deg)
            assert run.poll() is None and time.monotonic() < deadline, run.stderr.read()
            time.sleep(0.1)
        run.kill()
        run.wait(timeout=30)
        t_kill = time.monotonic()
        axis = _inner_axis(table_url)
        while watchdog_s and not (axis["state"] == "Fault" and axis["rate_deg_s"] == 0.0):
            assert time.monotonic() < t_kill + 10.0, axis
            time.sleep(0.1)
            axis = _inner_axis(table_url)
        if watchdog_s:
            assert axis["fault_code"] == 0x8130
            assert abs(axis["position_deg"]) < 350.0  # stopped before the turn's end
            # the next run will not start on it: one line, before any motion
            again = _forked.run(BENCH + [
                "run", "spin-check", "-q", "--set", f"imu.port={pty}",
                "--set", f"table.port={table_url}", "--out", str(tmp_path / "again")],
                capture_output=True, text=True, timeout=90)
            one_line_error(again, "fault 0x8130 latched", "fell silent",
                           f"bench table reset inner --port {table_url}", code=4)
            said = _forked.run(BENCH + ["table", "status", "--port", table_url],
                               capture_output=True, text=True, timeout=60).stdout
            assert "Fault:33072" in said and "stopped itself when its host fell silent" in said
        else:
            time.sleep(1.0)
            axis = _inner_axis(table_url)
            assert (axis["state"], axis["fault_code"]) == ("Moving", 0)
    finally:
        server.terminate()
        server.communicate(timeout=10)


def test_a_table_left_away_from_home_holds_the_run_before_any_motion(tmp_path: Path):
    """Every path starts at 0 deg on both axes. A spin-check's path ends at 90 deg on
    each: a second run on that table, unhomed, would make a good IMU look wired wrong,
    so it refuses to start, and nothing moves."""
    server, pty, table_url = _serve()
    run = BENCH + ["run", "spin-check", "-q", "--set", f"imu.port={pty}", "--set",
                   f"table.port={table_url}", "--set", "procedure.spin-check.dwell_s=3"]
    try:
        first = _forked.run(run + ["--out", str(tmp_path / "first")], capture_output=True,
                            text=True, timeout=90)
        assert first.returncode == 0, first.stderr[-2000:]
        left_at = _inner_axis(table_url)["position_deg"]
        assert abs(left_at) > 1.0, left_at  # the path's end, not home
        out = tmp_path / "second"
        p = _forked.run(run + ["--out", str(out)], capture_output=True, text=True,
                        timeout=90)
        err = one_line_error(p, f"table axis 1 (inner) at {left_at:.4f} deg",
                             "expected it at its home, 0 deg", "bench table home")
        assert "wired" not in err
        assert json.loads((out / "result.json").read_text())["status"] == "failed"
        assert _inner_axis(table_url)["position_deg"] == left_at  # nothing moved
    finally:
        server.terminate()
        server.communicate(timeout=10)

"""Signals and kills at random moments of a run, through the CLI (issue 11 items 1, 2, 4).

The moments are drawn from fixed seeds, so a failure names a reproducible draw. Time 0
of a draw is when the process catches SIGTERM (its ``SigCgt`` mask in /proc): before
that the interpreter itself is starting and the bench has no code running yet. The
draws are scaled by one undisturbed run; a run that ends before its moment, on a machine
whose load fell meanwhile, or whose record was final before the signal, is run again
with the moment sooner.
"""

from __future__ import annotations

import json
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import _forked
import pytest
from _short_selfcal import SHORT_SELFCAL_SETS

# a self-calibration of the same turns, shortened (216 s of path instead of 615 s)
SHORT_SELFCAL = [a for s in SHORT_SELFCAL_SETS for a in ("--set", s)]
# a run that ends before its moment (the machine got quicker than the reference run)
# is run again with the moment this much sooner, up to RETRIES runs in all
RETRIES, SOONER = 3, 0.6
FINAL_S = 0.1  # the record written this soon after a signal was final before it
PHASES = ("start-up", "loading kernels", "opening devices", "running", "processing",
          "writing the report")


def catches_sigterm(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("SigCgt:"):
                    return bool(int(line.split()[1], 16) >> (signal.SIGTERM - 1) & 1)
    except FileNotFoundError:
        pass
    return False


def start(out: Path, procedure: str, *args: str,
          fresh: bool = False) -> tuple[subprocess.Popen, float]:
    """A ``bench run`` and the monotonic time at which it catches SIGTERM; ``fresh``: in a
    new interpreter (its imports after the handler's install are the start-up phase),
    else forked from pre-imported modules (tests/_forked.py)."""
    popen = subprocess.Popen if fresh else _forked.Popen
    p = popen([sys.executable, "-m", "bench", "run", procedure, "--sim", "-q",
               "--out", str(out), *args],
              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not catches_sigterm(p.pid):
        assert p.poll() is None and time.monotonic() < deadline, "no signal handler"
        time.sleep(0.001)
    return p, time.monotonic()


def at_moment(launch, delay_s: float, act=None) -> tuple[subprocess.Popen, int, float] | None:
    """The first of ``RETRIES`` runs (``launch(attempt)`` -> process, its time 0) still
    going ``delay_s`` after its time 0, each try sooner than the last, with its attempt
    and delay, or None. ``act(process, attempt)``, at the moment, acts on it and says
    whether the moment counts (False: it came too late after all)."""
    for attempt in range(RETRIES):
        p, t0 = launch(attempt)
        time.sleep(max(0.0, t0 + delay_s - time.monotonic()))
        if p.poll() is None and (act is None or act(p, attempt)):
            return p, attempt, delay_s
        p.communicate()  # ended before its moment: the machine got quicker
        delay_s *= SOONER
    return None


def final_before(out: Path, wall_s: float) -> bool:
    """Whether the run's record was final (completed) before ``wall_s`` (time.time()): a
    signal after that changes nothing, by design (bench/cli.py)."""
    f = out / "result.json"
    return result(out)["status"] == "completed" and f.stat().st_mtime <= wall_s + FINAL_S


def result(out: Path) -> dict:
    return json.loads((out / "result.json").read_text())


def replay(run: Path, out: Path) -> subprocess.CompletedProcess:
    return _forked.run([sys.executable, "-m", "bench", "replay", str(run), "--out",
                        str(out)], capture_output=True, text=True, timeout=300)


def full_run_s(tmp_path: Path, procedure: str, *args: str, fresh: bool = False) -> float:
    """Seconds from catching SIGTERM to exit of an undisturbed run (it completes)."""
    p, t0 = start(tmp_path / "whole", procedure, *args, fresh=fresh)
    _, err = p.communicate(timeout=300)
    assert p.returncode == 0, err
    return time.monotonic() - t0


@pytest.mark.slow
def test_sigterm_at_random_moments_exits_3_with_a_consistent_result(tmp_path):
    """From start-up to report writing, a SIGTERM always ends in exit 3 and result.json
    ``aborted`` naming SIGTERM and the phase; report.md is there. One run in three goes
    through the wire, the others direct."""
    transports = [[] if i % 3 == 0 else ["--set", "sim.transport=direct"] for i in range(8)]
    # moments over 0.85 of an undisturbed run: a run a little quicker than the one
    # measured (the machine's load changes) still meets most of them
    whole_s = 0.85 * full_run_s(tmp_path, "spin-check", *transports[1], fresh=True)
    rng = random.Random(20261216)
    delays = [rng.uniform(0.0, 1.0) * whole_s for _ in range(8)]
    phases, sent = [], 0
    for i, (delay, transport) in enumerate(zip(delays, transports)):
        sig: dict = {}

        def terminate(p: subprocess.Popen, attempt: int, i=i, sig=sig) -> bool:
            p.send_signal(signal.SIGTERM)
            sig["t"], sig["wall"] = time.monotonic(), time.time()
            sig["err"] = p.communicate(timeout=120)[1]
            return not (p.returncode == 0 and final_before(tmp_path / f"run{i}-{attempt}",
                                                           sig["wall"]))

        run = at_moment(lambda a, i=i, transport=transport: start(
            tmp_path / f"run{i}-{a}", "spin-check", *transport, fresh=True), delay, terminate)
        if run is None:
            continue
        p, attempt, delay = run
        out = tmp_path / f"run{i}-{attempt}"
        t_sig, err = sig["t"], sig["err"]
        sent += 1
        assert p.returncode == 3, (i, delay, err)
        assert time.monotonic() - t_sig <= 5.0, (i, delay)  # a loaded machine; see below
        res = result(out)
        assert res["status"] == "aborted", (i, delay, res["reason"])
        assert res["reason"].startswith("stopped by SIGTERM"), res["reason"]
        phase = res["reason"].rsplit("(phase: ", 1)[1].rstrip(")")
        assert phase in PHASES, res["reason"]
        phases.append(phase)
        assert res["procedure"] == "spin-check" and res["started_at"]
        assert 0.0 <= res["duration_s"] <= 11.0
        assert (out / "report.md").read_text().startswith("# spin-check: aborted")
        if res["imu"]["samples"]:
            assert (out / "raw" / "imu.bin").is_file() or (out / "raw").is_dir()
    assert sent >= 5, f"only {sent} of 8 moments fell inside the run"
    print("phases hit:", phases)
    assert len(set(phases)) >= 2


@pytest.mark.slow
def test_kill_9_at_random_moments_of_a_self_calibration_replays_aborted(tmp_path):
    """kill -9 at any moment after the record exists: the directory replays, and the
    replay says ``aborted``, the run having ended without its result. One kill in
    three through the wire."""
    transports = [[] if i % 3 == 0 else ["--set", "sim.transport=direct"] for i in range(6)]
    whole_s = full_run_s(tmp_path, "self-calibration", *SHORT_SELFCAL, *transports[1])
    rng = random.Random(9)
    delays = [rng.uniform(0.0, 1.0) * whole_s for _ in range(6)]
    killed = 0
    for i, (delay, transport) in enumerate(zip(delays, transports)):
        def launch(attempt: int, transport=transport, i=i) -> tuple[subprocess.Popen, float]:
            out = tmp_path / f"run{i}-{attempt}"
            p, _ = start(out, "self-calibration", *SHORT_SELFCAL, *transport)
            deadline = time.monotonic() + 60
            while not (out / "result.json").exists():  # the record's first moment
                assert p.poll() is None and time.monotonic() < deadline, p.stderr.read()
                time.sleep(0.001)
            return p, time.monotonic()

        run = at_moment(launch, delay)
        if run is None:
            continue
        p, attempt, delay = run
        out = tmp_path / f"run{i}-{attempt}"
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=30)
        killed += 1
        rep = replay(out, tmp_path / f"replay{i}")
        if result(out)["status"] != "running":  # killed after its final record was written
            # nothing to recover: a wire run replays, a direct one recorded no IMU data
            # and its replay says so
            assert rep.returncode == (2 if transport else 0), (i, delay, rep.stderr)
            continue
        assert rep.returncode in (0, 4), (i, delay, rep.stderr)  # 4: no figures yet
        again = result(tmp_path / f"replay{i}")
        assert again["status"] == "aborted", (i, delay, again["reason"])
        assert again["reason"].startswith("the run ended without a result (killed?)")
        assert again["procedure"] == "self-calibration"
    assert killed >= 4, f"only {killed} of 6 moments fell inside the run"


@pytest.mark.slow
def test_ctrl_c_while_running_exits_3_within_2_s_through_the_wire(tmp_path):
    """Ctrl-C mid-path (real-time pacing, through the wire): exit 3 within 2 s, the
    table's stops within 0.1 s of IMU time of the abort, report.md written."""
    out = tmp_path / "run"
    p, _ = start(out, "spin-check", "--speed", "1")
    f = out / "raw" / "imu.bin"
    deadline = time.monotonic() + 60
    while not (f.exists() and f.stat().st_size > 0):
        assert p.poll() is None and time.monotonic() < deadline
        time.sleep(0.005)
    time.sleep(3.0)
    p.send_signal(signal.SIGINT)
    t_sig = time.monotonic()
    _, err = p.communicate(timeout=60)
    exit_s = time.monotonic() - t_sig
    assert p.returncode == 3, err
    assert exit_s <= 2.0, exit_s
    res = result(out)
    assert res["status"] == "aborted" and "(phase: running)" in res["reason"]
    t_abort = float(res["reason"].split("IMU time ")[1].split(" s")[0])
    stops = [line for line in (out / "raw" / "table.log").read_text().splitlines()
             if ":stop" in line]
    assert len(stops) == 2 and all(abs(float(s.split()[0]) - t_abort) <= 0.1 for s in stops)
    assert (out / "report.md").is_file()


def test_sigterm_in_start_up_records_aborted_with_its_phase(tmp_path):
    """At once, as the process can catch it: exit 3, aborted in start-up, nothing opened."""
    out = tmp_path / "run"
    p, _ = start(out, "spin-check", fresh=True)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 3, err
    res = result(out)
    assert res["status"] == "aborted"
    assert res["reason"] == "stopped by SIGTERM (phase: start-up)"
    assert not (out / "raw" / "imu.bin").exists()
    assert (out / "report.md").is_file()


@pytest.mark.slow
def test_a_terminal_hangup_stops_the_table_and_records_aborted(tmp_path):
    """SIGHUP to the whole process group, as when the terminal closes or an SSH session
    drops, mid-path through the wire: exit 3, both axes stopped (the simulated devices'
    process ignores the hangup, as a real table would not hear it), ``aborted`` naming
    SIGHUP, report.md written."""
    import os

    out = tmp_path / "run"
    p = subprocess.Popen([sys.executable, "-m", "bench", "run", "spin-check", "--sim", "-q",
                          "--speed", "1", "--out", str(out)], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, start_new_session=True)
    f = out / "raw" / "imu.bin"
    deadline = time.monotonic() + 60
    while not (f.exists() and f.stat().st_size > 0):
        assert p.poll() is None and time.monotonic() < deadline, p.stderr.read()
        time.sleep(0.005)
    time.sleep(2.0)
    os.killpg(p.pid, signal.SIGHUP)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 3, err
    res = result(out)
    assert res["status"] == "aborted", res["reason"]
    assert res["reason"].startswith("stopped by SIGHUP") and "(phase: running)" in res["reason"]
    stops = [line for line in (out / "raw" / "table.log").read_text().splitlines()
             if ":stop" in line]
    assert len(stops) == 2, stops
    assert (out / "report.md").read_text().startswith("# spin-check: aborted")

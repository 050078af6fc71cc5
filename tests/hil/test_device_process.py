"""The simulated devices of a wire run in a process of their own
(bench/hardware/device_process.py), on loopback TCP and a pty, or on CAN links: they are
not in the bench's process, a Ctrl-C to the whole process group still lets the runner
stop the table, a device process that dies is a one-line hardware error, and it dies
with the bench."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import _forked
import pytest

from bench import settings
from bench.hardware.simulated import SimHardware
from drivers.table.base import Axis

SPIN = ["--set", "procedure.spin-check.repeats=4"]  # 41 s of path
CAN = ["--set", "imu.protocol=can-imu", "--set", "table.protocol=cia402"]
PROTOCOLS = pytest.mark.parametrize("bus", ["serial", "can"])


def _children(pid: int) -> list[int]:
    try:
        return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def _gone(pid: int) -> bool:
    """Ended (a zombie nobody reaped counts as ended)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return True
    return "\nState:\tZ" in status


def _start(out: Path, *args: str, **kw: object) -> subprocess.Popen:
    return _forked.Popen([sys.executable, "-m", "bench", "run", "spin-check", "--sim",
                          "--out", str(out), "-q", *SPIN, *args],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def _device_pid_once_streaming(p: subprocess.Popen, out: Path) -> int:
    """The device process of a bench run, once IMU bytes are recorded."""
    deadline = time.monotonic() + 60
    files = (out / "raw" / "imu.bin", out / "raw" / "imu.log")
    while time.monotonic() < deadline:
        assert p.poll() is None, p.communicate()
        kids = _children(p.pid)
        if kids and any(f.exists() and f.stat().st_size > 0 for f in files):
            return kids[0]
        time.sleep(0.01)
    raise AssertionError("no device process streaming")


def test_the_world_and_its_emulators_run_in_another_process():
    cfg = settings.load_config()  # wire: kvh1750 and scpi-table on loopback TCP
    with SimHardware(cfg.settings) as hw:
        proc = hw.devices.process
        assert proc.is_alive() and proc.pid != os.getpid()
        names = {t.name for t in threading.enumerate()}
        assert not any(n.startswith(("imu-", "scpi")) for n in names), names
        # the drivers here talk to the servers there: the table answers over TCP and
        # the world seen from here is the same world
        assert hw.table.status(Axis.INNER).state == "InPosition"
        assert hw.world.axis_status(Axis.INNER).position_deg == 0.0
        assert hw.imu_label.startswith("IMU kvh1750 on socket://127.0.0.1:")
    assert not proc.is_alive() and proc.exitcode == 0  # closed and joined at teardown


def test_simulated_can_devices_run_in_another_process_too():
    cfg = settings.load_config(sets=CAN[1::2])
    with SimHardware(cfg.settings) as hw:
        proc = hw.devices.process
        assert proc.is_alive() and proc.pid != os.getpid()
        names = {t.name for t in threading.enumerate()}
        assert not any(n.startswith("imu-") for n in names), names
        assert hw.table.status(Axis.OUTER).state == "InPosition"  # SDOs over the link
        assert hw.imu_label.startswith("IMU can-imu on can://link/bench-imu-")
    assert not proc.is_alive() and proc.exitcode == 0


@pytest.mark.slow
@PROTOCOLS
def test_ctrl_c_to_the_process_group_still_stops_the_table(tmp_path, bus):
    out = tmp_path / "run"
    p = _start(out, "--speed", "4", *(CAN if bus == "can" else ()), start_new_session=True)
    child = _device_pid_once_streaming(p, out)
    time.sleep(0.5)
    os.killpg(p.pid, signal.SIGINT)  # what a terminal's Ctrl-C does: the whole group
    _, stderr = p.communicate(timeout=30)
    assert p.returncode == 3, stderr
    assert len(stderr.strip().splitlines()) == 1 and "Traceback" not in stderr, stderr
    rows = [line.split(" ", 1)[1] for line in
            (out / "raw" / "table.log").read_text().splitlines()]
    if bus == "can":  # the controlword's halt bit, on both nodes
        stops = [r for r in rows if "write 0x6040:00=271" in r]
        assert sorted(stops) == [f"node {n} write 0x6040:00=271 -> OK" for n in (1, 2)], \
            rows[-6:]
    else:
        stops = [r for r in rows if r.startswith(":stop")]
        assert sorted(stops) == [":stop 1 -> OK", ":stop 2 -> OK"], rows[-6:]
    assert _gone(child)


@pytest.mark.slow
@PROTOCOLS
def test_a_device_process_that_dies_is_a_one_line_hardware_error(tmp_path, bus):
    out = tmp_path / "run"
    # paced (about 4 s of wall): unpaced, a busy host can let the 41 s path end before
    # the kill below lands, and the run then completes
    p = _start(out, "--speed", "10", *(CAN if bus == "can" else ()))
    child = _device_pid_once_streaming(p, out)
    os.kill(child, signal.SIGKILL)
    _, stderr = p.communicate(timeout=30)
    assert p.returncode == 4, stderr
    assert "Traceback" not in stderr, stderr
    *stops, error = stderr.strip().splitlines()
    # the table went with it: the runner says its axes were not confirmed stopped
    assert all(line.startswith("bench: axis ") and "did not stop" in line for line in stops)
    assert error.startswith("bench: spin-check failed: ")
    # the bench finds the process gone before its next command or read, unless the
    # closed pty or socket (they close as the process dies) is met first
    assert "simulated devices: their process ended (killed by signal 9)" in error \
        or re.search(r"(table|IMU kvh1750) on '?socket://|CAN link bench-", error), stderr


@pytest.mark.slow
def test_the_device_process_dies_with_the_bench(tmp_path):
    out = tmp_path / "run"
    p = _start(out)
    child = _device_pid_once_streaming(p, out)
    os.kill(p.pid, signal.SIGKILL)
    p.communicate(timeout=10)
    deadline = time.monotonic() + 10
    while not _gone(child):
        assert time.monotonic() < deadline, "the device process outlived the bench"
        time.sleep(0.01)


def test_a_bring_up_error_in_the_device_process_is_raised_here_as_itself():
    from drivers.errors import UsageError

    cfg = settings.load_config()
    bad = cfg.settings.model_copy(  # past validation: only the emulator can refuse it
        update={"imu": cfg.settings.imu.model_copy(update={"protocol": "kvh9999"})})
    before = set(_children(os.getpid()))
    with pytest.raises(UsageError, match=r"^serial IMU protocol 'kvh9999': expected "
                                         r"kvh1750 or stim300$"):
        with SimHardware(bad):
            pass
    assert all(_gone(pid) for pid in set(_children(os.getpid())) - before)

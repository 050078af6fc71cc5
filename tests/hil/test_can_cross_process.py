"""CAN across processes, as a lab runs it: ``bench sim serve ... --can
can://udp_multicast/<group>`` in one process, ``bench imu read`` / ``bench table`` in
others, all talking over python-can's ``udp_multicast`` interface (UDP multicast on the
host; no vcan module needed).

Each test has its own multicast group and its own UDP port (python-can's ``port``
option, set for every process of the test through python-can's ``CAN_CONFIG``
environment variable), so parallel runs on one host never hear each other. Over CAN
without flow control the IMU emulator runs at real time, so the reads take wall time.
"""

from __future__ import annotations

import json
import math
import os
import select
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager

import _forked
import numpy as np
import pytest

from bench.nav.earth import EARTH_RATE_RAD_S, gravity
from bench.nav.trapezoid import move_duration_s, move_profile
from drivers.sim.scenario import SimSettings

BENCH = [sys.executable, "-m", "bench"]
SETTINGS = SimSettings.from_config({"sim": {"scenario": "paper", "seed": 1}})

pytestmark = [pytest.mark.timeout(60), pytest.mark.slow]


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def can_env() -> dict[str, str]:
    """The environment of every process of one test: one UDP port of its own."""
    return {**os.environ, "PYTHONWARNINGS": "ignore",
            "CAN_CONFIG": json.dumps({"port": _free_udp_port()})}


@contextmanager
def served(*commands: list[str], env: dict[str, str],
           timeout_s: float = 15.0) -> Iterator[list[str]]:
    """Start ``bench sim serve <args>`` for each command at once; yield the addresses they
    print; stop them all with SIGTERM in any case and check each shut down cleanly (exit
    3, no traceback)."""
    procs = [_forked.Popen(BENCH + ["sim", "serve", *args], env=env, text=True,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE)
             for args in commands]
    errs: list[str] = []
    hung: list[bool] = []
    try:
        urls = []
        for args, proc in zip(commands, procs):
            ready, _, _ = select.select([proc.stdout], [], [], timeout_s)
            urls.append(proc.stdout.readline().strip() if ready else "")
            assert urls[-1], f"'bench sim serve {' '.join(args)}' printed no address"
        yield urls
    finally:
        for proc in procs:
            proc.terminate()
        for proc in procs:
            try:
                errs.append(proc.communicate(timeout=5)[1])
                hung.append(False)
            except subprocess.TimeoutExpired:
                proc.kill()
                errs.append(proc.communicate()[1])
                hung.append(True)
    for args, proc, err, stuck in zip(commands, procs, errs, hung):
        assert not stuck, f"'bench sim serve {' '.join(args)}' ignored SIGTERM"
        assert proc.returncode == 3 and "Traceback" not in err, err


def bench(args: list[str], env: dict[str, str], timeout_s: float = 30.0) -> str:
    out = _forked.run(BENCH + args, env=env, capture_output=True, text=True,
                      timeout=timeout_s)
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_canimu_cross_process_read(can_env):
    """A reader in another process gets every sample at the configured rate, in real
    time, with a second emulator on another group of the same port not heard at all."""
    rate_hz, seconds = 400.0, 3.0
    n = int(seconds * rate_hz)
    url = "can://udp_multicast/239.74.163.21"
    decoy = "can://udp_multicast/239.74.163.22"  # same port, other group: must stay apart
    with served(["imu", "--protocol", "can-imu", "--can", url, "--rate", f"{rate_hz:g}"],
                ["imu", "--protocol", "can-imu", "--can", decoy, "--seed", "5"],
                env=can_env) as printed:
        assert printed == [url, decoy]
        out = json.loads(bench(["imu", "read", "--protocol", "can-imu", "--port", url,
                                "--rate", f"{rate_hz:g}", "--seconds", f"{seconds:g}",
                                "--timeout", "5", "--json"], can_env))
    assert out["protocol"] == "can-imu" and out["rate_hz"] == rate_hz
    assert out["slots"] == out["frames"] == n
    assert out["crc_errors"] == out["lost_samples"] == out["resyncs"] == 0
    # Real time: the emulator paces by the host clock, the reader counts wall time. On a
    # loaded 2-core machine the pacing thread wakes late and the stream's end comes late
    # (25 % seen at load 8); never early, and unpaced it would be x10
    assert 0.5 * rate_hz < out["measured_rate_hz"] < 1.1 * rate_hz, out
    # A static paper-scenario IMU: |f| is normal gravity, |w| is Earth rate, within the
    # scenario's sensor errors (<= 100 ug + 100 ppm; 0.02 deg/h + 120 ppm).
    g = gravity(math.radians(SETTINGS.latitude_deg), SETTINGS.height_m)
    assert abs(np.linalg.norm(out["mean_accel_mps2"]) - g) < 2.5e-3
    assert abs(np.linalg.norm(out["mean_gyro_rad_s"]) - EARTH_RATE_RAD_S) < 3e-7


def _udp_rows() -> list[list[str]]:
    """The host's UDP sockets, a row of /proc/net/udp and udp6 each, split in columns."""
    rows: list[list[str]] = []
    for name in ("/proc/net/udp", "/proc/net/udp6"):
        try:
            with open(name, encoding="ascii") as f:
                rows += [row.split() for row in f.read().splitlines()[1:]]
        except OSError:
            continue
    return rows


def _udp_sockets_on(port: int) -> int:
    """UDP sockets on the host bound to ``port`` (Linux /proc)."""
    return sum(1 for row in _udp_rows() if row[1].endswith(f":{port:04X}"))


def _udp_drops_of(pid: int) -> int | None:
    """Datagrams the kernel dropped on the UDP sockets of process ``pid`` (a full
    receive queue), from /proc/net/udp's ``drops`` column; None when it cannot be told."""
    try:
        links = [os.readlink(f"/proc/{pid}/fd/{fd}") for fd in os.listdir(f"/proc/{pid}/fd")]
    except OSError:
        return None
    inodes = {link[len("socket:["):-1] for link in links if link.startswith("socket:[")}
    drops = [int(row[-1]) for row in _udp_rows() if row[9] in inodes]  # 9: the inode
    return sum(drops) if drops else None


def _rmem_max() -> int:
    try:
        with open("/proc/sys/net/core/rmem_max", encoding="ascii") as f:
            return int(f.read())
    except (OSError, ValueError):
        return 0


def test_canimu_reader_stall_loses_nothing(can_env):
    """A reader stopped for 1.5 s (as by a long computation holding the GIL) loses no
    sample: the frames wait in the bus's deep receive queue. With the kernel's default
    queue the same stall lost ~120 of the 300 samples, unseen by the 4-bit counter (2
    counted lost, a measured rate of 177 Hz): the kernel's drop count of the reader's
    socket, read after the stall, is what sees them whatever the host's load (the rate
    also falls when the loaded host starves the emulator or the reader)."""
    if _rmem_max() < 1 << 20:
        pytest.skip("net.core.rmem_max below 1 MiB: the receive queue cannot be deepened")
    rate_hz, seconds, stall_s = 200.0, 5.0, 1.5
    port = json.loads(can_env["CAN_CONFIG"])["port"]
    url = "can://udp_multicast/239.74.163.24"
    with served(["imu", "--protocol", "can-imu", "--can", url], env=can_env):
        reader = _forked.Popen(
            BENCH + ["imu", "read", "--protocol", "can-imu", "--port", url, "--seconds",
                     f"{seconds:g}", "--timeout", "5", "--json"],
            env=can_env, text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        try:
            deadline = time.monotonic() + 15.0
            while _udp_sockets_on(port) < 2:  # the emulator's socket, then the reader's
                assert reader.poll() is None and time.monotonic() < deadline, \
                    reader.stderr.read() if reader.poll() is not None else "no reader bus"
                time.sleep(0.02)
            time.sleep(0.5)  # reading by now
            os.kill(reader.pid, signal.SIGSTOP)
            time.sleep(stall_s)
            drops = _udp_drops_of(reader.pid)  # the stall's, before the queue drains
            os.kill(reader.pid, signal.SIGCONT)
            stdout, stderr = reader.communicate(timeout=30)
        finally:
            if reader.poll() is None:
                reader.kill()
                reader.communicate()
    assert reader.returncode == 0, stderr
    out = json.loads(stdout)
    n = int(seconds * rate_hz)
    assert out["slots"] == out["frames"] == n
    assert out["crc_errors"] == out["lost_samples"] == 0
    # samples lost in whole counter periods: the kernel dropped their datagrams
    assert drops == 0, f"{drops} datagrams dropped by the reader's receive queue"


def _status(url: str, env: dict[str, str]) -> dict:
    return json.loads(bench(["table", "status", "--port", url, "--json"], env))["axes"]


def test_cia402_cross_process_move_and_status(can_env):
    """``bench table`` processes drive the simulated CiA 402 drives in another process by
    SDO: a status read mid-move lies on the trapezoid, the move ends on target in time."""
    lim = SETTINGS.table_limits
    rate, acc = lim.max_rate_deg_s, lim.max_accel_deg_s2
    target_deg = 4.0 * rate**2 / acc  # ramp, cruise for 3 ramp times, ramp: 5 ramp times
    total_s = move_duration_s(target_deg, rate, acc)
    url = "can://udp_multicast/239.74.163.23"
    with served(["table", "--can", url], env=can_env) as printed:
        assert printed == [url]
        axes = _status(url, can_env)
        for a in ("1", "2"):  # power-up: at zero, power stage off
            assert axes[a]["position_deg"] == 0.0 and axes[a]["state"] == "InPosition"
            assert (axes[a]["interlock"], axes[a]["mode"]) == ("Open", "Off")

        t0 = time.monotonic()
        assert bench(["table", "move", "inner", f"{target_deg:g}", "--port", url],
                     can_env).strip() == "OK"
        t1 = time.monotonic()
        mid = _status(url, can_env)["1"]
        t2 = time.monotonic()
        assert (mid["state"], mid["interlock"], mid["mode"]) == ("Moving", "Closed", "Position")
        assert 0.0 < mid["position_deg"] < target_deg
        # Where on the trapezoid this position is, and the rate it has there.
        grid_s = np.linspace(0.0, total_s, 200001)
        ref_p, _ = move_profile(grid_s, target_deg, rate, acc)
        t_mid = float(np.interp(mid["position_deg"], ref_p, grid_s))
        _, ref_v = move_profile(np.array([t_mid]), target_deg, rate, acc)
        # The rate SDO follows the position SDO by a few ms: allow three world ticks (200 Hz)
        # of acceleration between them.
        assert mid["rate_deg_s"] == pytest.approx(ref_v[0], abs=3 * acc / SETTINGS.rate_hz)
        # Real time: the move began after t0, the read was done by t2.
        assert t_mid < t2 - t0 + 0.05

        # The move began before t1: it is over by t1 + total_s, give or take the clock.
        end = _status(url, can_env)
        while end["1"]["state"] == "Moving" and time.monotonic() < t1 + total_s + 5.0:
            time.sleep(0.2)
            end = _status(url, can_env)
        assert time.monotonic() - t0 > total_s  # not faster than the trapezoid
        assert end["1"]["position_deg"] == target_deg and end["1"]["rate_deg_s"] == 0.0
        assert end["1"]["state"] == "InPosition"
        assert end["2"]["position_deg"] == 0.0  # the other axis never moved

        # A move with --wait from yet another process: on target, not before its time.
        outer_deg = -20.0
        t3 = time.monotonic()
        done = json.loads(bench(["table", "move", "outer", f"{outer_deg:g}", "--wait", "10",
                                 "--json", "--port", url], can_env))["axes"]["2"]
        assert time.monotonic() - t3 >= move_duration_s(outer_deg, rate, acc)
        assert (done["position_deg"], done["rate_deg_s"], done["state"]) == \
            (outer_deg, 0.0, "InPosition")


_HOST = """
import sys, time
from drivers.table.base import Axis
from drivers.table.cia402 import Cia402Table
table = Cia402Table(sys.argv[1], watchdog_s=float(sys.argv[2]))
table.open()
table.enable(Axis.INNER)
table.set_rate(Axis.INNER, 10.0)
print("turning", flush=True)
time.sleep(60)
"""


def _killed_host(url: str, watchdog_s: float, env: dict[str, str]) -> None:
    """A host process that sets the inner axis turning at 10 deg/s, killed with SIGKILL
    (nothing of it runs after: no stop, no close)."""
    host = subprocess.Popen([sys.executable, "-c", _HOST, url, str(watchdog_s)], env=env,
                            stdout=subprocess.PIPE, text=True)
    try:
        ready, _, _ = select.select([host.stdout], [], [], 20.0)
        assert ready and host.stdout.readline().strip() == "turning"
    finally:
        host.send_signal(signal.SIGKILL)
        host.wait()


def test_cia402_table_stops_by_itself_when_its_host_is_killed(can_env):
    """With the host watchdog armed, the drives stop when the host process dies (kill -9:
    no runner can stop them then); without it, the axis turns on after its host."""
    url = "can://udp_multicast/239.74.163.25"
    with served(["table", "--can", url], env=can_env):
        _killed_host(url, 0.0, can_env)
        time.sleep(1.0)
        left = _status(url, can_env)["1"]
        assert (left["state"], left["rate_deg_s"]) == ("Moving", 10.0)
        bench(["table", "stop", "inner", "--port", url], can_env)

        _killed_host(url, 1.0, can_env)
        t_kill = time.monotonic()
        axis = _status(url, can_env)["1"]
        while axis["state"] != "Fault" and time.monotonic() < t_kill + 10.0:
            time.sleep(0.1)
            axis = _status(url, can_env)["1"]
        assert axis["state"] == "Fault" and axis["fault_code"] == 0x8130
        # latched at once, then a ramp to rest at 30 deg/s^2 (1/3 s from 10 deg/s)
        while axis["rate_deg_s"] != 0.0 and time.monotonic() < t_kill + 10.0:
            time.sleep(0.1)
            axis = _status(url, can_env)["1"]
        assert axis["rate_deg_s"] == 0.0 and axis["state"] == "Fault"
        rest = axis["position_deg"]
        time.sleep(0.5)
        assert _status(url, can_env)["1"]["position_deg"] == rest  # held there

        # the commissioning check by hand: not on a faulted table; once it is reset, it
        # passes and leaves no fault behind
        check = ["table", "watchdog-test", "inner", "--watchdog", "1", "--json", "--port",
                 url]
        refused = _forked.run(BENCH + check, env=can_env, capture_output=True, text=True,
                              timeout=60)
        assert refused.returncode == 4 and "0x8130" in refused.stderr, refused.stderr
        bench(["table", "reset", "inner", "--port", url], can_env)
        report = json.loads(bench(check, can_env))
        assert report["passed"] and report["faults_cleared_on_axes"] == [1]
        assert _status(url, can_env)["1"]["fault_code"] == 0


def _hex_ip(address: str) -> str:
    """An IPv4 address as /proc/net/{igmp,udp} print it."""
    return "".join(f"{int(b):02X}" for b in reversed(address.split(".")))


def _igmp_devices(group: str) -> set[str]:
    """Interfaces on which some socket of the host joined ``group`` (/proc/net/igmp)."""
    devices, current = set(), None
    with open("/proc/net/igmp", encoding="ascii") as f:
        for line in f.read().splitlines()[1:]:
            if not line[:1].isspace():
                current = line.split()[1]
            elif line.split()[0] == _hex_ip(group):
                devices.add(current)
    return devices


def _udp_bound_addresses(port: int) -> list[str]:
    with open("/proc/net/udp", encoding="ascii") as f:
        rows = [r.split()[1] for r in f.read().splitlines()[1:]]
    return [r.split(":")[0] for r in rows if r.endswith(f":{port:04X}")]


def test_udp_multicast_stays_on_the_loopback_interface(can_env):
    """The emulator and a reader in two processes share a udp_multicast bus that never
    touches another interface: each socket is bound to the group (not 0.0.0.0), the group
    is joined on lo only, and not one datagram to it shows on any other interface
    (captured with a packet socket where the host allows one)."""
    group = "239.74.163.25"
    url = f"can://udp_multicast/{group}"
    port = json.loads(can_env["CAN_CONFIG"])["port"]
    try:
        sniffer = socket.socket(socket.AF_PACKET, socket.SOCK_DGRAM, socket.htons(0x0800))
        sniffer.settimeout(0.05)
    except (PermissionError, AttributeError, OSError):
        sniffer = None  # not allowed here: the /proc checks below still hold
    seen: dict[str, int] = {}
    try:
        with served(["imu", "--protocol", "can-imu", "--can", url], env=can_env):
            reader = _forked.Popen(
                BENCH + ["imu", "read", "--protocol", "can-imu", "--port", url,
                         "--seconds", "2", "--timeout", "5", "--json"],
                env=can_env, text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
            deadline = time.monotonic() + 20.0
            while len(_udp_bound_addresses(port)) < 2 and reader.poll() is None:
                assert time.monotonic() < deadline, "no reader bus"
                time.sleep(0.02)
            bound = _udp_bound_addresses(port)
            joined = _igmp_devices(group)
            while reader.poll() is None and sniffer is not None:
                try:
                    packet, (ifname, *_rest) = sniffer.recvfrom(65535)
                except TimeoutError:
                    continue
                if packet[16:20] == socket.inet_aton(group):  # IPv4 destination
                    seen[ifname] = seen.get(ifname, 0) + 1
            stdout, stderr = reader.communicate(timeout=30)
    finally:
        if sniffer is not None:
            sniffer.close()
    assert reader.returncode == 0, stderr
    assert json.loads(stdout)["frames"] == 400
    assert len(bound) >= 2 and set(bound) == {_hex_ip(group)}, bound
    assert joined == {"lo"}, joined
    if sniffer is not None:
        assert seen.get("lo", 0) > 0, seen          # the capture works: the frames are there
        assert set(seen) == {"lo"}, seen            # and nowhere else

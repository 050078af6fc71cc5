"""Wire-level end-to-end IMU tests: emulators on a real pty, loopback TCP and a python-can
virtual bus, read by the real drivers and the real CLI.

The CAN runs here keep emulator and reader in one process on python-can's ``virtual``
interface, where fault counts can be matched exactly; CAN across processes
(``udp_multicast``) is tested in test_can_cross_process.py (docs/protocols.md)."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import threading
import time

import _forked
import numpy as np
import pytest

from bench.cli import main as bench_main
from bench.commands.imu import read_imu
from bench.nav.earth import EARTH_RATE_RAD_S, gravity
from drivers.imu import open_imu
from drivers.sim.imu_emulator import ImuFaults, serve_imu
from drivers.sim.scenario import SimSettings
from drivers.sim.world import World

pytestmark = pytest.mark.slow  # end-to-end procedure runs: the full tier

BENCH = [sys.executable, "-m", "bench"]
LAT_RAD = math.radians(39.9)


def world(rate_hz: float = 200.0, seed: int = 1) -> World:
    return World(SimSettings.from_config({"imu": {"rate_hz": rate_hz}, "sim": {"seed": seed}}))


def start_server(args: list[str]) -> tuple[subprocess.Popen, str]:
    proc = _forked.Popen(BENCH + ["sim", "serve", "imu", *args], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    url = proc.stdout.readline().strip()
    assert url, proc.stderr.read()
    return proc, url


def bench_json(args: list[str], timeout_s: float = 60.0) -> dict:
    out = _forked.run(BENCH + args, capture_output=True, text=True, timeout=timeout_s)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def assert_static_physics(result: dict) -> None:
    """A static paper-scenario IMU: |f| is normal gravity, |w| is Earth rate (within the
    Table 2 errors: <= 100 ug + 100 ppm, and 0.02 deg/h + 120 ppm)."""
    g = gravity(LAT_RAD, 50.0)
    assert abs(np.linalg.norm(result["mean_accel_mps2"]) - g) < 2.5e-3
    assert abs(np.linalg.norm(result["mean_gyro_rad_s"]) - EARTH_RATE_RAD_S) < 3e-7


def test_kvh_pty_cli_clean():
    proc, url = start_server(["--protocol", "kvh1750", "--pty", "--seconds", "3"])
    try:
        assert url.startswith("/dev/")
        result = bench_json(["imu", "read", "--port", url, "--protocol", "kvh1750",
                             "--seconds", "3", "--json"])
    finally:
        proc.terminate()
        proc.wait(5)
    assert result["protocol"] == "kvh1750" and result["rate_hz"] == 200
    assert isinstance(result["rate_hz"], int)  # 200, as cli.md shows it
    assert result["frames"] == 600
    assert result["crc_errors"] == result["lost_samples"] == result["resyncs"] == 0
    assert_static_physics(result)


def test_kvh_pty_cli_corruption_counts_exact(tmp_path):
    report = tmp_path / "injected.json"
    proc, url = start_server(["--protocol", "kvh1750", "--pty", "--rate", "1000",
                              "--seconds", "5", "--corrupt-rate", "1e-4", "--fault-seed", "7",
                              "--report", str(report)])
    try:
        result = bench_json(["imu", "read", "--port", url, "--rate", "1000", "--seconds", "5",
                             "--json"])
        assert proc.wait(10) == 0
    finally:
        proc.kill()
    expected = json.loads(report.read_text())["expected"]
    assert expected["corrupted"] >= 5                 # the test exercises something
    assert result["rate_hz"] == 1000
    assert result["crc_errors"] == expected["crc_errors"]
    assert result["lost_samples"] == expected["lost_samples"]
    assert result["frames"] == 5000 - expected["lost_samples"]


def test_kvh_tcp_mute_imu_with_drops():
    """An IMU that streams at once and answers no command: rate from configuration."""
    w = world(rate_hz=500.0)
    faults = ImuFaults(drop_rate=0.01, seed=3, answer_commands=False)
    with serve_imu(w, "kvh1750", tcp="127.0.0.1:0", faults=faults, seconds=4.0) as srv:
        assert srv.url.startswith("socket://127.0.0.1:")
        imu = open_imu("kvh1750", srv.url, rate_hz=500)
        result = read_imu(imu, 4.0, 500, 2.0)
        assert imu.answers_commands is False
        exp = srv.injected.expected(0)
    assert exp["dropped"] > 5
    assert result["rate_hz"] == 500 and result["crc_errors"] == 0
    assert result["lost_samples"] == exp["lost_samples"]


def test_stim300_pty_with_silence():
    w = world(rate_hz=250.0)
    faults = ImuFaults(silence_at_s=1.0, silence_s=0.2, corrupt_rate=2e-4, seed=11)
    with serve_imu(w, "stim300", pty=True, faults=faults, seconds=3.0) as srv:
        imu = open_imu("stim300", srv.url, rate_hz=250)
        result = read_imu(imu, 3.0, 250, 2.0)
        exp = srv.injected.expected(0)
    assert exp["silent"] == 50 and exp["corrupted"] > 0
    assert result["lost_samples"] == exp["lost_samples"]
    assert result["frames"] == 750 - exp["lost_samples"]
    assert_static_physics(result)


def test_canimu_virtual_bus_cli(capsys):
    w = world(rate_hz=200.0)
    faults = ImuFaults(corrupt_rate=5e-4, drop_rate=2e-3, seed=5)
    url = "can://virtual/hil-imu"
    done = {}

    def reader() -> None:
        done["code"] = bench_main(["imu", "read", "--port", url, "--protocol", "can-imu",
                                   "--seconds", "4", "--json"])
    t = threading.Thread(target=reader)
    t.start()
    time.sleep(0.3)                        # the reader's bus is up before frames flow
    with serve_imu(w, "can-imu", can_url=url, speed=20.0, faults=faults, seconds=4.0) as srv:
        t.join(30)
        exp = srv.injected.expected(0)
    assert done["code"] == 0
    result = json.loads(capsys.readouterr().out)
    assert exp["corrupted"] > 0 and exp["dropped"] > 0
    assert result["crc_errors"] == exp["crc_errors"]
    assert result["lost_samples"] == exp["lost_samples"]
    assert_static_physics(result)


def run_cli(args: list[str]) -> tuple[int, str]:
    out = _forked.run(BENCH + args, capture_output=True, text=True, timeout=30)
    return out.returncode, out.stderr.strip()


def test_bad_input_one_line_errors(tmp_path):
    code, err = run_cli(["imu", "read", "--port", "loop://", "--protocol", "xsens"])
    assert code == 2 and "xsens" in err and "kvh1750" in err and len(err.splitlines()) == 1
    code, err = run_cli(["imu", "read", "--port", "/dev/ttyNOPE9", "--seconds", "1"])
    assert code == 4 and "/dev/ttyNOPE9" in err and len(err.splitlines()) == 1
    code, err = run_cli(["imu", "read", "--port", "can:/x", "--protocol", "can-imu"])
    assert code == 2 and "can://<interface>/<channel>" in err
    code, err = run_cli(["imu", "read", "--port", "loop://", "--seconds", "0.001", "--rate",
                         "200"])
    assert code == 2 and "less than one sample slot" in err and len(err.splitlines()) == 1
    code, err = run_cli(["table", "move", "inner", "10", "--wait", "0", "--port", "loop://"])
    assert code == 2 and "--wait" in err and "> 0" in err
    for port in ("socket://garbage", "socket://127.0.0.1:99999", "foo://bar"):
        code, err = run_cli(["imu", "read", "--port", port, "--seconds", "1"])
        assert code == 2 and port in err and "expected" in err and len(err.splitlines()) == 1
        code, err = run_cli(["table", "status", "--port", port])
        assert code == 2 and port in err and "expected" in err and len(err.splitlines()) == 1


@pytest.fixture
def raw_pty():
    master, slave = os.openpty()
    import tty
    tty.setraw(slave)
    yield master, os.ttyname(slave)
    os.close(master)
    os.close(slave)


def test_wrong_baud_garbage_and_silence(raw_pty, capsys):
    master, path = raw_pty
    stop = threading.Event()

    def garbage() -> None:          # what a wrong baud rate looks like: random bytes
        rng = np.random.default_rng(0)
        while not stop.is_set():
            try:
                os.write(master, rng.integers(0, 256, 512, dtype=np.uint8).tobytes())
            except OSError:
                return
            time.sleep(0.005)
    t = threading.Thread(target=garbage, daemon=True)
    t.start()
    code = bench_main(["imu", "read", "--port", path, "--protocol", "stim300",
                       "--seconds", "2"])
    stop.set()
    t.join()
    err = capsys.readouterr().err.strip()
    assert code == 4 and path in err and "without one valid stim300 frame" in err
    assert len(err.splitlines()) == 1
    code = bench_main(["imu", "read", "--port", path, "--protocol", "stim300",
                       "--seconds", "1", "--timeout", "0.3"])
    err = capsys.readouterr().err.strip()
    assert code == 4 and "no byte for 0.3 s" in err and path in err


def test_same_seed_same_bytes(tmp_path):
    """Deterministic simulation: two emulators, same seed and faults, same wire bytes."""
    from bench.recorder import Recorder

    streams = []
    for k in range(2):
        faults = ImuFaults(corrupt_rate=1e-3, drop_rate=1e-2, seed=9, answer_commands=False)
        with serve_imu(world(seed=4), "kvh1750", pty=True, faults=faults, seconds=2.0) as srv:
            rec = Recorder(tmp_path / f"r{k}")
            imu = open_imu("kvh1750", srv.url, rate_hz=200, raw_sink=rec)
            imu.command_timeout_s = 0.05
            read_imu(imu, 2.0, 200, 2.0)
            rec.close()
        streams.append((tmp_path / f"r{k}" / "raw" / "imu.bin").read_bytes())
    assert len(streams[0]) > 390 * 36 and streams[0] == streams[1]


def test_kvh_rate_refused_is_one_line():
    """The simulated kvh1750 keeps its world's rate; asking for another is reported."""
    with serve_imu(world(rate_hz=200.0), "kvh1750", pty=True, seconds=2.0) as srv:
        imu = open_imu("kvh1750", srv.url)
        with pytest.raises(Exception) as err:
            read_imu(imu, 1.0, 1000, 1.0)
    msg = str(err.value)
    assert "asked for 1000 Hz" in msg and "DR,200" in msg and srv.url in msg
    assert type(err.value).__name__ == "ProtocolError"


def scpi(sock, line: str) -> str:
    sock.sendall((line + "\n").encode())
    reply = b""
    while not reply.endswith(b"\n"):
        reply += sock.recv(256)
    return reply.decode().strip()


def test_imu_senses_what_the_table_does():
    """IMU and table emulators on one world: a 10 deg/s inner-axis rate shows up in the
    IMU's y gyro (axis 1 turns about r's y axis)."""
    import socket

    from drivers.sim.table_scpi import serve_scpi

    w = world(rate_hz=200.0)
    table = serve_scpi(w, tcp="127.0.0.1:0")
    try:
        host, port = table.url.removeprefix("socket://").split(":")
        with socket.create_connection((host, int(port)), timeout=2) as sock:
            assert scpi(sock, ":interlock:close 1") == "OK"
            assert scpi(sock, ":mode:rate 1") == "OK"
            assert scpi(sock, ":demand:rate 1,10") == "OK"
            with serve_imu(w, "kvh1750", pty=True, seconds=3.0) as srv:
                imu = open_imu("kvh1750", srv.url)
                batches = []
                with imu:
                    imu.configure()
                    try:
                        while sum(len(b) for b in batches) < 600:
                            batches.append(imu.read(2.0))
                    except EOFError:
                        pass
    finally:
        table.close()
    from drivers.imu.base import ImuBatch

    data = ImuBatch.concat(batches)
    steady = data.dtheta_rad[data.time_s > 1.0]           # after the 1/3 s ramp
    rate_y = steady[:, 1].mean() * 200.0
    earth_up = EARTH_RATE_RAD_S * math.sin(LAT_RAD)
    # within the Table 2 y scale factor (-95 ppm) and drift; Earth's up rate adds on
    assert abs(rate_y - math.radians(10.0) - earth_up) < math.radians(10.0) * 2e-4 + 1e-6


def test_canimu_backpressure_in_process():
    """speed=None on CAN with the reader's backlog wired in: as fast as the reader reads,
    never more than the backlog ahead, nothing lost."""
    from drivers.sim.can_imu_emulator import BACKLOG_CAN_FRAMES, CanImuServer

    imu = open_imu("can-imu", "can://virtual/hil-bp")
    imu.open()
    srv = CanImuServer(world(), "can://virtual/hil-bp", seconds=10.0)
    srv.backlog = imu
    peak, n = 0, 0
    t0 = time.monotonic()
    try:
        srv.start()
        while n < 2000:
            peak = max(peak, imu.pending_frames())
            n += len(imu.read(1.0))
    finally:
        srv.close()
        imu.close()
    assert n == 2000 and imu.health.lost_samples == 0 and imu.health.crc_errors == 0
    assert peak <= BACKLOG_CAN_FRAMES + 3 * 256
    assert time.monotonic() - t0 < 10.0                 # faster than real time


def test_tcp_end_of_stream_keeps_the_last_bytes():
    """The emulator closes after 2 s of IMU time; the reader asks for 3 s, so it stops at
    the end of the stream, and the frames sent just before the close are all there."""
    with serve_imu(world(), "stim300", tcp="127.0.0.1:0", speed=5.0, seconds=2.0) as srv:
        result = read_imu(open_imu("stim300", srv.url, rate_hz=200), 3.0, 200, 2.0)
    assert result["frames"] == 400 and result["slots"] == 400
    assert result["lost_samples"] == 0

"""Recorder and replay: raw bytes/frames recorded before decoding, replayed through the
same decoder to the same samples and counts; files survive kill -9 (flushed <= 1 s)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import can
import numpy as np
import pytest

from bench.recorder import Recorder
from drivers.errors import UsageError
from drivers.imu import kvh1750, open_imu
from drivers.imu.base import ImuBatch
from drivers.imu.replay import ReplayImu
from drivers.sim.imu_emulator import ImuFaults, serve_imu
from drivers.sim.scenario import SimSettings
from drivers.sim.world import World


def live_and_replay(imu, rec, seconds: float):
    batches = []
    with imu:
        rate = imu.configure()
        while sum(len(b) for b in batches) < seconds * rate * 0.9:
            try:
                batches.append(imu.read(1.0))
            except EOFError:
                break
    live = ImuBatch.concat(batches)
    rec.close()
    replay = ReplayImu(rec.raw_dir)
    with replay:
        again = ImuBatch.concat(list(replay.batches()))
    return live, imu.health, again, replay.health


def assert_same(live, live_health, again, replay_health):
    assert len(live) > 0
    for name in ("index", "dtheta_rad", "dv_mps", "status", "counter"):
        np.testing.assert_array_equal(getattr(live, name), getattr(again, name))
    for name in ("frames", "crc_errors", "lost_samples", "resyncs", "bytes_received"):
        assert getattr(live_health, name) == getattr(replay_health, name), name


def test_serial_record_replay_identical(tmp_path):
    world = World(SimSettings.from_config({}))
    faults = ImuFaults(corrupt_rate=5e-4, drop_rate=5e-3, seed=2)
    with serve_imu(world, "kvh1750", pty=True, faults=faults, seconds=3.0) as srv:
        rec = Recorder(tmp_path)
        rec.write_meta(protocol="kvh1750", rate_hz=200.0, port=srv.url)
        imu = open_imu("kvh1750", srv.url, raw_sink=rec)
        live, lh, again, rh = live_and_replay(imu, rec, 3.0)
    assert lh.crc_errors > 0 and lh.lost_samples > 0
    assert_same(live, lh, again, rh)
    meta = json.loads((tmp_path / "raw" / "meta.json").read_text())
    assert meta["protocol"] == "kvh1750" and meta["rate_hz"] == 200.0
    # the file holds exactly the bytes the driver received
    assert (tmp_path / "raw" / "imu.bin").stat().st_size == lh.bytes_received


def test_can_record_replay_identical(tmp_path):
    world = World(SimSettings.from_config({}))
    faults = ImuFaults(corrupt_rate=1e-3, drop_rate=3e-3, seed=4)
    url = "can://virtual/rec-test"
    rec = Recorder(tmp_path)
    rec.write_meta(protocol="can-imu", rate_hz=200.0)
    imu = open_imu("can-imu", url, raw_sink=rec)
    imu.open()
    with serve_imu(world, "can-imu", can_url=url, speed=20.0, faults=faults, seconds=2.0):
        batches = []
        try:
            while True:
                batches.append(imu.read(0.5))
        except Exception:  # noqa: BLE001 - ImuSilent ends the CAN stream
            pass
    imu.close()
    rec.close()
    live = ImuBatch.concat(batches)
    replay = ReplayImu(tmp_path)
    again = ImuBatch.concat(list(replay.batches()))
    assert imu.health.crc_errors > 0
    assert_same(live, imu.health, again, replay.health)


def test_table_log_format(tmp_path):
    with Recorder(tmp_path) as rec:
        rec.log_table(12.5, ":demand:delta 1,720\n", "OK\n")
        rec.log_table(13.0, ":read:position? 1", "361.25")
    lines = (tmp_path / "raw" / "table.log").read_text().splitlines()
    assert lines == ["12.500000 :demand:delta 1,720 -> OK",
                     "13.000000 :read:position? 1 -> 361.25"]


@pytest.mark.parametrize("meta, words", [
    (None, "meta.json': missing; expected the meta.json the recorder writes"),
    ({"protocol": "kvh1750", "rate_hz": "abc"},
     "rate_hz = 'abc'; expected a positive finite number"),
    ({"protocol": "kvh1750", "rate_hz": 0}, "rate_hz = 0; expected a positive finite"),
    ({"protocol": "kvh1750", "rate_hz": float("inf")}, "rate_hz = inf; expected"),
])
def test_replay_imu_names_a_missing_or_garbled_meta_json(tmp_path, meta, words):
    """Exit 2 (UsageError) naming meta.json, never a ValueError of float('abc')."""
    (tmp_path / "imu.bin").write_bytes(b"")
    if meta is not None:
        (tmp_path / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(UsageError) as err:
        ReplayImu(tmp_path)
    assert f"recording '{tmp_path / 'meta.json'}'" in str(err.value)
    assert words in str(err.value), str(err.value)


CHILD = textwrap.dedent("""
    import sys, time, can
    from bench.recorder import Recorder
    rec = Recorder(sys.argv[1])
    for k in range(200):
        rec.write_bytes(bytes([k % 256]) * 100)
        rec.write_can(can.Message(arbitration_id=0x100 + k % 3, data=bytes([k % 256] * 8),
                                  is_extended_id=False, timestamp=1.0 + k))
        rec.log_table(k * 0.1, "cmd %d" % k, "OK")
    print("written", flush=True)
    time.sleep(60)
""")


def test_survives_kill_9(tmp_path):
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(tmp_path)],
                            stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "written"
        time.sleep(1.2)                          # flushed at least once a second
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(5)
    raw = tmp_path / "raw"
    data = (raw / "imu.bin").read_bytes()
    assert data == b"".join(bytes([k % 256]) * 100 for k in range(200))
    frames = list(can.CanutilsLogReader(str(raw / "imu.log")))
    assert len(frames) == 200
    assert [bytes(f.data) for f in frames] == [bytes([k % 256] * 8) for k in range(200)]
    assert [f.arbitration_id for f in frames[:3]] == [0x100, 0x101, 0x102]
    assert len((raw / "table.log").read_text().splitlines()) == 200


def test_raw_sink_sees_bytes_before_decoding(tmp_path):
    """A chunk that cannot be decoded (garbage) is still recorded first."""
    rec = Recorder(tmp_path)
    master, slave = os.openpty()
    import tty
    tty.setraw(slave)
    path = os.ttyname(slave)
    good = kvh1750.encode(np.zeros((5, 3)), np.zeros((5, 3)), 200.0)
    imu = open_imu("kvh1750", path, raw_sink=rec, rate_hz=200)
    imu.command_timeout_s = 0.05
    with imu:
        imu.configure()
        os.write(master, b"\x01\x02garbage" + good)
        got = []
        deadline = time.monotonic() + 2
        while sum(len(b) for b in got) < 5 and time.monotonic() < deadline:
            got.append(imu.read(0.5))
    rec.close()
    os.close(master)
    os.close(slave)
    assert (tmp_path / "raw" / "imu.bin").read_bytes() == b"\x01\x02garbage" + good
    assert sum(len(b) for b in got) == 5


def test_can_lines_are_python_cans_candump_lines(tmp_path):
    """imu.log holds exactly what python-can's CanutilsLogWriter writes for the same
    frames: standard, extended, remote, error and FD frames, rx and tx, named and
    numbered channels, and times missing or before the first frame's."""
    import io

    def frames() -> list[can.Message]:
        return [
            can.Message(timestamp=10.5, arbitration_id=0x101, data=bytes(range(8)),
                        is_extended_id=False),
            can.Message(timestamp=10.75, arbitration_id=0x1ABCDE, data=b"\x01\x02",
                        is_extended_id=True, is_rx=False, channel=1),
            can.Message(timestamp=None, arbitration_id=0x7FF, is_remote_frame=True, dlc=4,
                        is_extended_id=False, channel="2"),
            can.Message(timestamp=3.0, arbitration_id=0x10, data=b"", is_extended_id=False,
                        channel="vcan0"),
            can.Message(timestamp=11.0, is_error_frame=True, data=b"\x00\x04",
                        is_extended_id=False),
            can.Message(timestamp=11.25, arbitration_id=0x123, is_fd=True,
                        bitrate_switch=True, error_state_indicator=True,
                        data=bytes(range(12)), is_extended_id=False),
            can.Message(timestamp=11.5, arbitration_id=0x124, is_fd=True,
                        data=bytes(range(64)), is_extended_id=False),
        ]

    reference = io.StringIO()
    writer = can.CanutilsLogWriter(reference, channel="imu")
    for m in frames():
        writer.on_message_received(m)
    rec = Recorder(tmp_path)
    sent = frames()
    rec.write_can_frames(sent[:2])
    rec.write_can(sent[2])
    rec.write_can_frames(sent[3:])
    rec.close()
    assert (tmp_path / "raw" / "imu.log").read_text() == reference.getvalue()


def test_a_durable_recorder_syncs_its_files_to_disk_each_flush(tmp_path, monkeypatch):
    """A hardware run's recorder (``durable``) has its files written to the disk by the
    flushing thread within a flush interval of a write, and again as it closes, so a
    power loss costs at most that; a simulated run's never syncs."""
    import bench.recorder as recorder_module

    synced: list[tuple[str, int]] = []
    real_fsync = os.fsync

    def fsync(fd: int) -> None:  # the real call, noted
        synced.append((os.path.basename(os.readlink(f"/proc/self/fd/{fd}")), fd))
        real_fsync(fd)

    monkeypatch.setattr(recorder_module.os, "fsync", fsync)
    for durable in (True, False):
        synced.clear()
        rec = Recorder(tmp_path / f"run-{durable}", flush_interval_s=0.1, durable=durable)
        rec.write_meta(protocol="kvh1750")
        rec.write_bytes(b"\xfe\x81\xff\x55" * 9)
        rec.log_table(0.0, ":stop 1", "OK")
        deadline = time.monotonic() + 5.0
        while durable and {"imu.bin", "table.log", "raw"} - {n for n, _ in synced}:
            assert time.monotonic() < deadline, synced
            time.sleep(0.02)
        names, before_close = {n for n, _ in synced}, len(synced)
        rec.close()
        if durable:
            assert {"meta.json.tmp", "imu.bin", "table.log", "raw"} <= names
            assert {"imu.bin", "table.log"} <= {n for n, _ in synced[before_close:]}
        else:
            assert synced == []
        assert (tmp_path / f"run-{durable}" / "raw" / "imu.bin").stat().st_size == 36

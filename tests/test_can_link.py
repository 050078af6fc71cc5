"""The bench's CAN link to its simulated devices' process (drivers/can_link.py): a real
socket pair between two processes, frames in SocketCAN's layout, and the simulated CAN
devices served through it give the bytes they give in threads on a virtual bus."""

from __future__ import annotations

import json
import os
import sys
import threading
import time

import _forked
import can
import numpy as np
import pytest

from bench import settings
from bench.hardware.simulated import SimHardware
from drivers import can_link
from drivers.can_bus import open_bus
from drivers.can_frames import FrameBlock
from drivers.errors import DeviceNotFound


def _echo_child(name: str, parent_end, child_end) -> int:
    """Fork a process that sends back every frame it receives on link ``name``, as one
    block per block and one Message per Message, until the bench's end closes."""
    pid = os.fork()
    if pid == 0:
        code = 1
        try:
            parent_end.close()
            can_link.adopt(name, child_end)
            bus = open_bus(f"can://link/{name}", preserve_timestamps=True)
            while True:
                items = bus.take(2.0, 10_000)
                if not items:
                    break
                for item in items:
                    if isinstance(item, FrameBlock):
                        bus.send_arrays(item.ids, item.data, item.stamps)
                    else:
                        bus.send(item)
            code = 0
        finally:
            os._exit(code)
    child_end.close()
    can_link.adopt(name, parent_end)
    return pid


def _frames(items) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    block = FrameBlock.join(items)
    assert block is not None
    return block.ids, block.data, block.stamps


def test_a_block_crosses_to_another_process_and_back_frame_for_frame():
    rng = np.random.default_rng(7)
    n = 5 * can_link.FRAMES_PER_DATAGRAM + 17  # several datagrams
    ids = rng.integers(0, 0x800, n)
    data = rng.integers(0, 256, (n, 8)).astype(np.uint8)
    stamps = np.arange(n) / 600.0
    pid = _echo_child("t-block", *can_link.make_link())
    bus = open_bus("can://link/t-block", preserve_timestamps=True)
    try:
        bus.send_arrays(ids, data, stamps)
        got: list = []
        while sum(len(x) for x in got) < n:
            part = bus.take(5.0, 3000)  # cut at the limit, in order
            assert part and sum(len(x) for x in part) <= 3000
            got += part
        back_ids, back_data, back_stamps = _frames(got)
        assert back_ids.tolist() == ids.tolist()
        assert np.array_equal(back_data, data) and np.array_equal(back_stamps, stamps)
        assert all(x.channel == "t-block" for x in got)  # the name, as on a virtual bus
    finally:
        bus.shutdown()
        assert os.waitpid(pid, 0)[1] == 0


def test_single_frames_keep_their_id_kind_length_and_flags():
    pid = _echo_child("t-one", *can_link.make_link())
    bus = open_bus("can://link/t-one", preserve_timestamps=True)
    sent = [can.Message(arbitration_id=0x601, data=b"\x40\x41\x60\x00\x00\x00\x00\x00",
                        is_extended_id=False, timestamp=1.25),
            can.Message(arbitration_id=0x1ABCDE12, data=b"\x01\x02\x03", timestamp=2.5),
            can.Message(arbitration_id=0x123, is_extended_id=False, is_remote_frame=True,
                        dlc=4, timestamp=3.0)]
    try:
        for m in sent:
            bus.send(m)
            back = bus.recv(5.0)
            assert back is not None
            assert (back.arbitration_id, back.is_extended_id, back.is_remote_frame,
                    back.dlc, bytes(back.data), back.timestamp) == \
                (m.arbitration_id, m.is_extended_id, m.is_remote_frame, m.dlc,
                 bytes(m.data), m.timestamp)
        with pytest.raises(can.CanOperationError, match="classic frames of at most 8"):
            bus.send(can.Message(arbitration_id=0x10, data=bytes(12), is_fd=True))
    finally:
        bus.shutdown()
        assert os.waitpid(pid, 0)[1] == 0


def test_a_closed_other_end_gives_no_frame_after_the_timeout_not_an_error():
    a, b = can_link.make_link()
    can_link.adopt("t-eof", a)
    bus = open_bus("can://link/t-eof")
    b.close()
    t0 = time.monotonic()
    assert bus.recv(0.2) is None
    assert 0.15 < time.monotonic() - t0 < 2.0  # waited the timeout, did not spin
    with pytest.raises(can.CanOperationError, match="t-eof"):
        bus.send(can.Message(arbitration_id=1, data=b"", is_extended_id=False))
    bus.shutdown()


def test_a_link_that_is_not_there_is_one_line_naming_it():
    with pytest.raises(DeviceNotFound) as err:
        open_bus("can://link/nowhere")
    assert "can://link/nowhere" in str(err.value) and "\n" not in str(err.value)


def _urls(cfg: settings.Config) -> tuple[str, str]:
    with SimHardware(cfg.settings) as hw:
        return hw.imu.url, hw.table.url


def test_simulated_can_devices_run_in_the_device_process_from_the_main_thread():
    cfg = settings.load_config(sets=["imu.protocol=can-imu", "table.protocol=cia402"])
    imu, table = _urls(cfg)
    assert imu.startswith("can://link/bench-imu-") and table.startswith(
        "can://link/bench-table-")
    # off the main thread the devices stay in threads, on virtual buses
    got: list[tuple[str, str]] = []
    worker = threading.Thread(target=lambda: got.append(_urls(cfg)))
    worker.start()
    worker.join(60)
    assert got and got[0][0].startswith("can://virtual/") \
        and got[0][1].startswith("can://virtual/")


def test_without_seqpacket_socket_pairs_the_can_devices_stay_in_threads(monkeypatch):
    assert can_link.available()  # Linux has them
    monkeypatch.setattr(can_link, "available", lambda: False)  # another system's answer
    cfg = settings.load_config(sets=["imu.protocol=can-imu", "table.protocol=cia402"])
    imu, table = _urls(cfg)
    assert imu.startswith("can://virtual/") and table.startswith("can://virtual/")


@pytest.mark.slow
def test_a_can_run_through_the_device_process_gives_the_bytes_of_one_in_threads(tmp_path):
    """The same spin-check with its devices in the device process (a plain run) and in
    threads on virtual buses (the bench run from a thread, as in a Dask worker)."""
    args = ["run", "spin-check", "--sim", "-q", "--set", "imu.protocol=can-imu",
            "--set", "table.protocol=cia402", "--out"]
    plain = _forked.run([*_forked.BENCH, *args, str(tmp_path / "process")],
                        capture_output=True, text=True, timeout=120)
    assert plain.returncode == 0, plain.stderr
    code = ("import sys, threading\nfrom bench.cli import main\ncodes = []\n"
            "t = threading.Thread(target=lambda: codes.append(main(sys.argv[1:])))\n"
            "t.start(); t.join(); sys.exit(codes[0] if codes else 9)\n")
    threaded = _forked.run([sys.executable, "-c", code, *args, str(tmp_path / "threads")],
                           capture_output=True, text=True, timeout=120)
    assert threaded.returncode == 0, threaded.stderr
    a, b = tmp_path / "process", tmp_path / "threads"
    for name in ("raw/imu.log", "raw/table.log", "report.md"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    ra, rb = (json.loads((d / "result.json").read_text()) for d in (a, b))
    ra.pop("started_at"), rb.pop("started_at")
    assert ra == rb and ra["status"] == "completed"
    assert (a / "raw/imu.log").read_text().splitlines()[0].split()[1].startswith("bench-imu-")

"""The block virtual bus (drivers/can_bus.py, drivers/can_frames.py): frames sent as
arrays reach a block reader as arrays and any other python-can reader as Messages, in
order, none lost or doubled; the recorder writes a block as the candump lines of its
Messages; the can-imu driver decodes either."""

from __future__ import annotations

import io
import itertools

import can
import numpy as np
import pytest

from bench.recorder import Recorder
from drivers.can_bus import BlockVirtualBus, open_bus, send_frames
from drivers.can_frames import FrameBlock
from drivers.imu import can_imu_codec
from drivers.imu.can_imu_driver import CanImu

_CHANNELS = itertools.count()


def _channel() -> str:
    return f"test-blocks-{next(_CHANNELS)}"


def _frames(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return (rng.integers(0, 0x800, n), rng.integers(0, 256, (n, 8)).astype(np.uint8),
            np.round(rng.uniform(0.0, 100.0, n), 6))


def test_a_block_reaches_a_block_reader_as_arrays_and_a_plain_reader_as_messages():
    ch = _channel()
    sender = open_bus(f"can://virtual/{ch}", preserve_timestamps=True)
    block_reader = open_bus(f"can://virtual/{ch}")
    plain = can.interface.Bus(interface="virtual", channel=ch)
    try:
        ids, data, stamps = _frames(50)
        send_frames(sender, ids, data, stamps)
        assert isinstance(block_reader, BlockVirtualBus) and block_reader.pending() == 50
        items = block_reader.take(1.0, 1000)
        assert len(items) == 1 and isinstance(items[0], FrameBlock)
        got = items[0]
        np.testing.assert_array_equal(got.ids, ids)
        np.testing.assert_array_equal(got.data, data)
        np.testing.assert_array_equal(got.stamps, stamps)
        assert got.channel == ch and got.is_rx and block_reader.pending() == 0
        msgs = [plain.recv(1.0) for _ in range(50)]
        assert plain.recv(0.0) is None
        assert [m.arbitration_id for m in msgs] == ids.tolist()
        assert [bytes(m.data) for m in msgs] == [bytes(r) for r in data]
        assert [m.timestamp for m in msgs] == stamps.tolist()
        assert all(m.is_rx and not m.is_extended_id and m.dlc == 8 for m in msgs)
    finally:
        for bus in (sender, block_reader, plain):
            bus.shutdown()


def test_recv_and_take_keep_the_order_of_blocks_and_single_frames_and_cut_at_the_limit():
    ch = _channel()
    sender = open_bus(f"can://virtual/{ch}", preserve_timestamps=True)
    plain_sender = can.interface.Bus(interface="virtual", channel=ch)
    reader = open_bus(f"can://virtual/{ch}")
    assert isinstance(reader, BlockVirtualBus)
    try:
        expected: list[int] = []
        for k in range(6):
            ids, data, stamps = _frames(7, seed=k)
            ids = ids % 0x400 + 0x400 * (k % 2)
            send_frames(sender, ids, data, stamps)
            expected += ids.tolist()
            plain_sender.send(can.Message(arbitration_id=k, data=bytes(8),
                                          is_extended_id=False))
            expected.append(k)
        assert reader.pending() == len(expected) == 48
        got: list[int] = []
        first = reader.recv(1.0)  # python-can's own read, out of a block
        assert first is not None
        got.append(first.arbitration_id)
        while reader.pending():
            items = reader.take(0.0, 5)
            taken = sum(len(i) if isinstance(i, FrameBlock) else 1 for i in items)
            assert 1 <= taken <= 5
            for item in items:
                got += item.ids.tolist() if isinstance(item, FrameBlock) \
                    else [item.arbitration_id]
        assert got == expected
        assert reader.take(0.05, 5) == []
    finally:
        for bus in (sender, plain_sender, reader):
            bus.shutdown()


def test_join_takes_standard_frames_and_refuses_what_a_block_cannot_carry():
    ids, data, stamps = _frames(4)
    block = FrameBlock(ids, data, stamps, "c", True)
    single = can.Message(arbitration_id=0x10, data=bytes(range(8)), is_extended_id=False,
                         timestamp=5.0, channel="c", is_rx=True)
    joined = FrameBlock.join([block, single])
    assert joined is not None and joined.ids.tolist() == [*ids.tolist(), 0x10]
    assert bytes(joined.data[-1]) == bytes(range(8)) and joined.stamps[-1] == 5.0
    for odd in (can.Message(arbitration_id=0x1ABCDE, data=bytes(8), is_extended_id=True,
                            channel="c"),
                can.Message(arbitration_id=0x10, data=b"\x01", is_extended_id=False,
                            channel="c"),
                can.Message(arbitration_id=0x10, data=bytes(8), is_extended_id=False,
                            channel="other")):
        assert FrameBlock.join([block, odd]) is None


@pytest.mark.parametrize("is_rx", [True, False])
def test_a_block_is_recorded_as_the_candump_lines_of_its_messages(tmp_path, is_rx):
    ids, data, stamps = _frames(300, seed=3)
    stamps = np.repeat(stamps[:100], 3)
    stamps[[0, 1, 7]] = [0.0, -0.0, -0.0]
    stamps[11] = np.nan
    block = FrameBlock(ids, data, stamps, "bench-imu-1", is_rx)
    reference = io.StringIO()
    writer = can.CanutilsLogWriter(reference, channel="imu")
    floor = 0.0
    for m in block.messages():
        t = m.timestamp
        m.timestamp = t if t >= floor else floor
        writer.on_message_received(m)
    rec = Recorder(tmp_path / "a")
    rec.write_can_block(block.split(100)[0])
    rec.write_can_block(block.split(100)[1])
    rec.close()
    other = Recorder(tmp_path / "b")
    other.write_can_frames(block.messages())
    other.close()
    text = (tmp_path / "a" / "raw" / "imu.log").read_text()
    assert text == (tmp_path / "b" / "raw" / "imu.log").read_text()
    assert text == reference.getvalue()


def test_the_driver_decodes_blocks_and_plain_frames_on_one_bus():
    ch = _channel()
    url = f"can://virtual/{ch}"
    imu = CanImu(url, rate_hz=200.0)
    imu.open()
    sender = open_bus(url, preserve_timestamps=True)
    plain = can.interface.Bus(interface="virtual", channel=ch)
    try:
        rng = np.random.default_rng(5)
        dtheta, dv = rng.normal(0, 1e-5, (40, 3)), rng.normal(0, 1e-3, (40, 3))
        enc = can_imu_codec.Encoder()
        ids, frames = enc.encode_frames(dtheta[:20], dv[:20])
        send_frames(sender, ids, frames, np.zeros(len(ids)))
        for m in enc.encode(dtheta[20:], dv[20:]):  # the rest one Message at a time
            plain.send(m)
        plain.send(can.Message(arbitration_id=0x1ABCDE, data=bytes(8), is_extended_id=True))
        got = []
        while sum(len(b.index) for b in got) < 40:
            got.append(imu.read(1.0))
        index = np.concatenate([b.index for b in got])
        angle = np.concatenate([b.dtheta_rad for b in got])
        assert index.tolist() == list(range(40))
        np.testing.assert_allclose(angle, dtheta, atol=can_imu_codec.GYRO_LSB_RAD)
        assert imu._decoder.health.extra["other_frames"] == 1
    finally:
        imu.close()
        sender.shutdown()
        plain.shutdown()

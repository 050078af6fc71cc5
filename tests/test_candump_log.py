"""drivers/candump_log.py against python-can's own reader: every line of a candump log
gives the frames ``can.CanutilsLogReader`` gives it, in order, whatever the chunks and
reads; a line python-can cannot read is counted and gives none; and a CAN recording
replays to the same result as through python-can, or, garbled, fails in one line."""

from __future__ import annotations

import io
import json
import shutil

import can
import numpy as np
import pytest

from bench.cli import main
from bench.recorder import Recorder
from drivers import candump_log
from drivers.can_frames import FrameBlock
from drivers.candump_log import CandumpLog, parse
from drivers.imu.can_imu_codec import encode, frames_of

GOOD = b"(12.500000) can0 1A3#0011AABBCCDDEEFF R\n"


def python_can(text: bytes) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray], int]:
    """The reference: python-can's reader line by line (universal newlines, as it reads
    a file), a line it raises on counted."""
    msgs, bad = [], 0
    for line in io.StringIO(text.decode("utf-8", "replace"), newline=None):
        try:
            msgs += list(can.CanutilsLogReader(io.StringIO(line)))
        except (ValueError, IndexError):
            bad += 1
    return frames_of(msgs) if msgs else (np.zeros(0, np.int64), np.zeros(0, bool),
                                         np.zeros((0, 8), np.uint8)), bad


def read_all(path, per_read: int) -> tuple[tuple[np.ndarray, ...], int]:
    log, parts = CandumpLog(path), []
    while (frames := log.read(per_read)) is not None:
        assert 0 < len(frames[0]) <= per_read
        parts.append(frames)
    log.close()
    if not parts:
        return (np.zeros(0, np.int64), np.zeros(0, bool), np.zeros((0, 8), np.uint8)), \
            log.unreadable
    return tuple(np.concatenate([p[k] for p in parts]) for k in range(3)), log.unreadable


def same(got, want) -> None:
    for g, w in zip(got, want):
        assert np.array_equal(g, w), (g, w)


def recorded_log(tmp_path):
    """A log the recorder wrote: blocks of can-imu frames, and single Messages of every
    other kind python-can writes."""
    rec = Recorder(tmp_path)
    msgs = encode(np.full((400, 3), 1e-5), np.full((400, 3), 1e-3))
    ids, _, data = frames_of(msgs)
    stamps = np.repeat(np.arange(400) / 200.0, 3)
    rec.write_can_block(FrameBlock(ids[:600], data[:600], stamps[:600], "bench-imu-1"))
    rec.write_can_frames([
        can.Message(arbitration_id=0x18FF1234, data=bytes(range(8)), is_extended_id=True,
                    timestamp=3.0, channel="can0"),
        can.Message(arbitration_id=0x123, is_remote_frame=True, dlc=4, timestamp=3.0,
                    is_extended_id=False, channel=1),
        can.Message(is_error_frame=True, timestamp=3.1, arbitration_id=0x20000080),
        can.Message(arbitration_id=0x101, data=b"\x01\x02\x03", is_extended_id=False,
                    timestamp=3.2, is_rx=False),
        can.Message(arbitration_id=0x102, data=bytes(12), is_fd=True, is_extended_id=False,
                    bitrate_switch=True, timestamp=3.3),
    ])
    rec.write_can_block(FrameBlock(ids[600:], data[600:], stamps[600:], "bench-imu-1",
                                   is_rx=False))
    rec.close()
    return tmp_path / "raw" / "imu.log"


@pytest.mark.parametrize("chunk_bytes", [64, 997, 1 << 20])
@pytest.mark.parametrize("per_read", [1, 7, 3000])
def test_a_recorded_log_gives_python_cans_frames_in_order(tmp_path, monkeypatch,
                                                          chunk_bytes, per_read):
    path = recorded_log(tmp_path)
    monkeypatch.setattr(candump_log, "CHUNK_BYTES", chunk_bytes)
    got, bad = read_all(path, per_read)
    want = frames_of(list(can.CanutilsLogReader(str(path))))
    same(got, want)
    assert bad == 0 and len(got[0]) == 1205


ODD_LINES = [
    b"\n",                                              # blank: no frame
    b"   \n",
    b"(1.0) can0 1a3#0011aabbccddeeff\n",               # lower case, no direction
    b"(1.0) can0 1A3#0011AABBCCDDEEFF T\n",
    b"(1.0) can0 1A3#0011AABBCCDDEEFF r\n",
    b"(1.0) can0 1A3#0011AABBCCDDEEFF R\r\n",           # CRLF
    b"  (1.0) can0 1A3#0011AABBCCDDEEFF R\n",           # leading space
    b"(1.0) can0 1A3#0011AABBCCDDEEFF R  \n",           # trailing spaces
    b"(1.0)\tcan0\t1A3#0011AABBCCDDEEFF\n",             # tabs
    b"(1.0) can0 1A3#0011AABB\rCCDDEEFF R\n",           # a lone CR: two lines to python-can
    b"(1.0) can0 12345678#0011AABBCCDDEEFF R\n",        # extended
    b"(1.0) can0 123#R\n",                              # remote
    b"(1.0) can0 123#R8\n",
    b"(1.0) can0 123##1001122334455667788\n",           # FD
    b"(1.0) can0 123#\n",                               # no data
    b"(1.0) can0 1A3#0011AABBCCDDEEF R\n",              # odd digit count
    b"(1.0) can0 1A3#0011AABBCCDDEEFG R\n",             # not hex: python-can raises
    b"(12.3) bench-imu-2 garbage\n",
    b"(1.0) can0 1A3#00\xff\xfeAABBCCDDEEFF R\n",       # not UTF-8
    b"(1.0) can0\n",
    b"1A3#0011AABBCCDDEEFF\n",
    b"(1.0) can0 1A3#0011AABBCCDDEEFF R",               # the last line, no newline
]


@pytest.mark.parametrize("chunk_bytes", [16, 1 << 20])
def test_every_other_line_gives_what_python_can_gives_or_is_counted(tmp_path, monkeypatch,
                                                                    chunk_bytes):
    text = b"".join(GOOD + line for line in ODD_LINES)
    path = tmp_path / "imu.log"
    path.write_bytes(text)
    monkeypatch.setattr(candump_log, "CHUNK_BYTES", chunk_bytes)
    got, bad = read_all(path, 5)
    want, want_bad = python_can(text)
    same(got, want)
    assert bad == want_bad == 6  # odd digits, a G, garbage, no frame, not UTF-8, no time
    assert len(got[0]) > len(ODD_LINES) + 1


def test_time_and_channel_are_read_for_their_shape_only():
    """A replay uses neither: a line python-can refuses for them alone gives its frame
    (the can-imu frame carries its own CRC, which the decoder checks)."""
    (ids, _, data), bad = parse(b"(x) a b 1A3#0011AABBCCDDEEFF R\n")
    assert bad == 0 and ids.tolist() == [0x1A3]
    assert bytes(data[0]) == bytes.fromhex("0011AABBCCDDEEFF")
    with pytest.raises(ValueError):
        list(can.CanutilsLogReader(io.StringIO("(x) a b 1A3#0011AABBCCDDEEFF R\n")))


@pytest.fixture(scope="module")
def can_run(tmp_path_factory):
    from bench.session import run_session

    d = tmp_path_factory.mktemp("can") / "spin"
    code, res = run_session("spin-check", d, sets=["imu.protocol=can-imu",
                                                   "table.protocol=cia402"],
                            seed=3, sim=True, quiet=True)
    assert code == 0, res
    return d, res


def test_a_can_recording_replays_to_the_result_of_python_cans_reader(can_run, tmp_path,
                                                                     monkeypatch):
    run, res = can_run
    assert main(["replay", str(run), "--out", str(tmp_path / "fast")]) == 0
    fast = json.loads((tmp_path / "fast" / "result.json").read_text())

    def python_can_read(log, max_frames):  # the reading this module replaced
        if not hasattr(log, "_msgs"):
            log._msgs = iter(can.CanutilsLogReader(str(log.path)))
        msgs = [m for _, m in zip(range(max_frames), log._msgs)]
        return frames_of(msgs) if msgs else None

    monkeypatch.setattr(CandumpLog, "read", python_can_read)
    assert main(["replay", str(run), "--out", str(tmp_path / "slow")]) == 0
    slow = json.loads((tmp_path / "slow" / "result.json").read_text())
    assert fast == slow
    assert fast["imu"]["samples"] == res["imu"]["samples"] > 2000


def test_a_garbled_line_fails_the_replay_in_one_line(can_run, tmp_path, capsys):
    run = tmp_path / "run"
    shutil.copytree(can_run[0], run)
    log = run / "raw" / "imu.log"
    lines = log.read_bytes().split(b"\n")
    lines[1000] = b"(5.0) bench-imu garbage"
    log.write_bytes(b"\n".join(lines))
    capsys.readouterr()
    code = main(["replay", str(run), "--out", str(tmp_path / "rep")])
    text = capsys.readouterr().err.strip()
    assert code == 4, text
    assert "Traceback" not in text and len(text.splitlines()) == 1, text
    again = json.loads((tmp_path / "rep" / "result.json").read_text())
    assert again["status"] == "failed"
    assert again["reason"].startswith(f"{log}: damaged: ")
    assert again["imu"]["crc_errors"] == 1


def python_cans_lines(ids, data, stamps, channel, is_rx) -> str:
    out = io.StringIO()
    writer = can.CanutilsLogWriter(out, channel="imu")
    for m in FrameBlock(ids, data, stamps, channel, is_rx).messages():
        writer.on_message_received(m)
    return out.getvalue()


STAMPS = {  # the times a recorder meets, and ones chosen to be hard to round
    "simulated": np.repeat(np.arange(4000) / 200.0, 3),
    "socketcan": np.round(1.7654e9 + np.cumsum(np.full(12000, 0.0016667)), 6),
    "random": np.sort(np.random.default_rng(4).uniform(0, 2e4, 12000)),
    "near ties": np.repeat(np.arange(1, 4001) * 1e-6 + 5e-7, 3),
    "huge": np.linspace(9e9, 9.1e9, 12000),
}


@pytest.mark.parametrize("family", STAMPS)
@pytest.mark.parametrize("is_rx", [True, False])
def test_a_blocks_lines_are_python_cans_lines(family, is_rx):
    stamps = STAMPS[family]
    rng = np.random.default_rng(len(family))
    ids = rng.integers(0, 0x800, stamps.shape[0])
    data = rng.integers(0, 256, (stamps.shape[0], 8), dtype=np.uint8)
    text = candump_log.format_lines(ids, data, stamps, "bench-imu-1", is_rx)
    if family in ("simulated", "socketcan", "random"):
        assert text is not None  # the compiled pass, not Python's formatting
    if text is not None:
        assert text.decode("ascii") == python_cans_lines(ids, data, stamps, "bench-imu-1",
                                                         is_rx)
    if family == "huge":
        assert text is None

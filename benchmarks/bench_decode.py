"""Decode throughput from in-memory buffers, and the ratios that matter, measured in one
run (medians of --repeats): kvh1750 and stim300 fed in 4096-byte chunks, and in chunks
of the serial driver's largest read (``READ_MAX_BYTES``, 64 KiB), against one whole
buffer, and can-imu samples/s against kvh1750 samples/s.

can-imu is also split in its two parts, beside the whole (python-can Messages in, the
headline ratio): reading the Messages into arrays (``frames_of``, python-can's one
object per frame) and decoding those arrays (``feed_frames``); and fed as the driver
reads, at most ``MAX_FRAMES_PER_READ`` frames a read: as python-can Messages (a kernel
bus such as socketcan) and as the blocks of the block virtual bus, which every simulated
CAN run reads (``FrameBlock``, ``feed_block``). And can-imu from its recording, the
candump log a replay reads: through python-can's ``CanutilsLogReader`` (one Message a
line) and through ``drivers.candump_log`` (numpy over blocks of lines), 3000 frames a
read as ``ReplayImu`` takes them.

    python benchmarks/bench_decode.py [--frames N] [--repeats R]
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import can
import numpy as np
from _common import cpu_model, median_s

from bench.recorder import _candump_block
from drivers.can_frames import FrameBlock
from drivers.candump_log import CandumpLog
from drivers.imu import can_imu_codec, kvh1750, stim300
from drivers.imu.can_imu_driver import MAX_FRAMES_PER_READ
from drivers.imu.serial_imu import READ_MAX_BYTES


def _median_rate(fn, n_items: int, repeats: int) -> float:
    return n_items / median_s(fn, repeats)


def _chunked(make, data: bytes, chunk: int):
    def run():
        d = make()
        for i in range(0, len(data), chunk):
            d.feed(data[i:i + chunk])
    return run


def _in_reads(msgs: list, per_read: int):
    reads = [msgs[i:i + per_read] for i in range(0, len(msgs), per_read)]

    def run():
        d = can_imu_codec.Decoder(1000.0)
        for r in reads:
            d.feed(r)
    return run


def _in_block_reads(ids: np.ndarray, data: np.ndarray, per_read: int):
    reads = [FrameBlock(ids[i:i + per_read], data[i:i + per_read],
                        np.zeros(len(ids[i:i + per_read])))
             for i in range(0, len(ids), per_read)]

    def run():
        d = can_imu_codec.Decoder(1000.0)
        for b in reads:
            d.feed_block(b)
    return run


def _from_log(path: Path, fast: bool, per_read: int = 3000):
    """Decode a candump log as a replay does: python-can's reader or CandumpLog."""
    def run():
        d = can_imu_codec.Decoder(1000.0)
        if fast:
            log = CandumpLog(path)
            while (frames := log.read(per_read)) is not None:
                d.feed_frames(*frames)
            log.close()
            return
        reader, msgs = can.CanutilsLogReader(str(path)), []
        for msg in reader:
            msgs.append(msg)
            if len(msgs) == per_read:
                d.feed(msgs)
                msgs = []
        d.feed(msgs)
    return run


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=400_000)
    ap.add_argument("--can-samples", type=int, default=100_000)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    n, n_can, r = args.frames, args.can_samples, max(args.repeats, 3)
    rng = np.random.default_rng(0)
    dtheta, dv = rng.normal(0, 1e-4, (n, 3)), rng.normal(0, 0.05, (n, 3))
    kvh = kvh1750.encode(dtheta, dv, 1000.0)
    stim = stim300.encode(dtheta, dv)
    msgs = can_imu_codec.encode(dtheta[:n_can], dv[:n_can])
    can_arrays = can_imu_codec.frames_of(msgs)
    damaged = np.frombuffer(kvh, np.uint8).copy()      # 1e-4 byte errors
    hit = rng.random(len(damaged)) < 1e-4
    damaged[hit] ^= 0x5A
    damaged_b = damaged.tobytes()
    make_kvh, make_stim = (lambda: kvh1750.Decoder(1000.0)), (lambda: stim300.Decoder(1000.0))
    make_kvh().feed(kvh[:3600])  # load the compiled kernels before timing
    can_imu_codec.Decoder(1000.0).feed(msgs[:30])
    tmp = tempfile.TemporaryDirectory(prefix="bench-decode-")
    log_path = Path(tmp.name) / "imu.log"
    log_path.write_bytes(_candump_block(FrameBlock(
        can_arrays[0], can_arrays[2], np.repeat(np.arange(n_can) / 1000.0, 3), "can0"), 0.0))

    out = {
        "cpu_model": cpu_model(), "repeats": r, "frames": n, "can_samples": n_can,
        "kvh1750_frames_per_s": _median_rate(lambda: make_kvh().feed(kvh), n, r),
        "kvh1750_chunked_4096B_frames_per_s": _median_rate(_chunked(make_kvh, kvh, 4096),
                                                           n, r),
        "kvh1750_chunked_read_max_frames_per_s": _median_rate(
            _chunked(make_kvh, kvh, READ_MAX_BYTES), n, r),
        "kvh1750_damaged_1e-4_frames_per_s": _median_rate(lambda: make_kvh().feed(damaged_b),
                                                          n, r),
        "stim300_frames_per_s": _median_rate(lambda: make_stim().feed(stim), n, r),
        "stim300_chunked_4096B_frames_per_s": _median_rate(_chunked(make_stim, stim, 4096),
                                                           n, r),
        "stim300_chunked_read_max_frames_per_s": _median_rate(
            _chunked(make_stim, stim, READ_MAX_BYTES), n, r),
        "canimu_samples_per_s": _median_rate(
            lambda: can_imu_codec.Decoder(1000.0).feed(msgs), n_can, r),
        "canimu_in_driver_reads_samples_per_s": _median_rate(
            _in_reads(msgs, MAX_FRAMES_PER_READ), n_can, r),
        "canimu_in_block_reads_samples_per_s": _median_rate(
            _in_block_reads(can_arrays[0], can_arrays[2], MAX_FRAMES_PER_READ), n_can, r),
        "canimu_frames_of_samples_per_s": _median_rate(
            lambda: can_imu_codec.frames_of(msgs), n_can, r),
        "canimu_feed_frames_samples_per_s": _median_rate(
            lambda: can_imu_codec.Decoder(1000.0).feed_frames(*can_arrays), n_can, r),
        "canimu_log_python_can_samples_per_s": _median_rate(_from_log(log_path, False),
                                                            n_can, r),
        "canimu_log_blocks_samples_per_s": _median_rate(_from_log(log_path, True), n_can, r),
        "canimu_encode_samples_per_s": _median_rate(
            lambda: can_imu_codec.Encoder().encode_frames(dtheta[:n_can], dv[:n_can]),
            n_can, r),
    }
    out["ratio_kvh1750_chunked_over_whole"] = (out["kvh1750_chunked_4096B_frames_per_s"]
                                               / out["kvh1750_frames_per_s"])
    out["ratio_stim300_chunked_over_whole"] = (out["stim300_chunked_4096B_frames_per_s"]
                                               / out["stim300_frames_per_s"])
    out["read_max_bytes"] = READ_MAX_BYTES
    for codec in ("kvh1750", "stim300"):
        out[f"ratio_{codec}_chunked_read_max_over_whole"] = (
            out[f"{codec}_chunked_read_max_frames_per_s"] / out[f"{codec}_frames_per_s"])
    out["ratio_canimu_over_kvh1750_samples_per_s"] = (out["canimu_samples_per_s"]
                                                      / out["kvh1750_frames_per_s"])
    out["target_canimu_over_kvh1750"] = 0.3
    out["canimu_frames_per_driver_read"] = MAX_FRAMES_PER_READ
    out["ratio_canimu_in_driver_reads_over_kvh1750_samples_per_s"] = (
        out["canimu_in_driver_reads_samples_per_s"] / out["kvh1750_frames_per_s"])
    out["ratio_canimu_in_block_reads_over_kvh1750_samples_per_s"] = (
        out["canimu_in_block_reads_samples_per_s"] / out["kvh1750_frames_per_s"])
    out["ratio_canimu_arrays_over_kvh1750_samples_per_s"] = (
        out["canimu_feed_frames_samples_per_s"] / out["kvh1750_frames_per_s"])
    for path in ("python_can", "blocks"):
        out[f"ratio_canimu_log_{path}_over_kvh1750_samples_per_s"] = (
            out[f"canimu_log_{path}_samples_per_s"] / out["kvh1750_frames_per_s"])
    tmp.cleanup()
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()

"""The simulated IMU's kvh1750 encoder, frames per second, in one run: as the emulator
calls it (``kvh1750.Encoder.encode`` on blocks of ``--block`` samples, the float32
remainders carried, each frame's CRC-32) and on one whole buffer; the decoder on the
same bytes beside it, and the strapdown kernel's samples per second as the unit the
#12 ratios use. Prints one JSON object (medians of ``--repeats``).

    python benchmarks/bench_encode.py [--samples N] [--block B] [--repeats R]
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from _common import cpu_model, median_s
from bench_runner_ratios import strapdown_s_per_sample

from drivers.imu import kvh1750

RATE_HZ = 200.0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=400_000)
    ap.add_argument("--block", type=int, default=741)  # the emulator's mean step
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    rng = np.random.default_rng(5)
    n = args.samples
    dtheta, dv = rng.normal(0, 1e-5, (n, 3)), rng.normal(0, 0.05, (n, 3))
    starts = range(0, n, args.block)
    kvh1750.Encoder(RATE_HZ).encode(dtheta[:10], dv[:10])  # load the compiled kernels

    def blocks() -> bytes:
        enc = kvh1750.Encoder(RATE_HZ)
        return b"".join(enc.encode(dtheta[k:k + args.block], dv[k:k + args.block])
                        for k in starts)

    def whole() -> bytes:
        return kvh1750.Encoder(RATE_HZ).encode(dtheta, dv)

    data = blocks()
    assert data == whole()  # the carried remainders do not depend on the blocks
    kvh1750.Decoder(RATE_HZ).feed(data[:360])
    encode_block_s = median_s(blocks, args.repeats)
    encode_whole_s = median_s(whole, args.repeats)
    decode_s = median_s(lambda: kvh1750.Decoder(RATE_HZ).feed(data), args.repeats)
    strapdown_s = strapdown_s_per_sample(n, args.repeats)
    print(json.dumps({
        "benchmark": "kvh1750 encoder", "cpu_model": cpu_model(), "samples": n,
        "block": args.block, "repeats": args.repeats,
        "encode_blocks_frames_per_s": n / encode_block_s,
        "encode_whole_frames_per_s": n / encode_whole_s,
        "decode_whole_frames_per_s": n / decode_s,
        "encode_blocks_ns_per_frame": 1e9 * encode_block_s / n,
        "strapdown_ns_per_sample": 1e9 * strapdown_s,
        "encode_blocks_over_strapdown": encode_block_s / n / strapdown_s,
    }, indent=1))


if __name__ == "__main__":
    main()

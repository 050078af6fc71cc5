"""Decode throughput from in-memory buffers (target: kvh1750 >= 2 M frames/s).

Prints one JSON object with the median of several runs:
    python benchmarks/bench_decode.py [--frames N] [--repeats R]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np

from drivers.imu import can_imu_codec, kvh1750, stim300


def _median_rate(fn, n_items: int, repeats: int) -> float:
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        rates.append(n_items / (time.perf_counter() - t0))
    return statistics.median(rates)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=1_000_000)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    n = args.frames
    rng = np.random.default_rng(0)
    dtheta, dv = rng.normal(0, 1e-4, (n, 3)), rng.normal(0, 0.05, (n, 3))
    kvh = kvh1750.encode(dtheta, dv, 1000.0)
    stim = stim300.encode(dtheta, dv)
    n_can = min(n, 20_000)
    msgs = can_imu_codec.encode(dtheta[:n_can], dv[:n_can])
    chunk = 4096
    damaged = np.frombuffer(kvh, np.uint8).copy()      # 1e-4 byte errors: general path
    hit = rng.random(len(damaged)) < 1e-4
    damaged[hit] ^= 0x5A
    damaged = damaged.tobytes()

    def kvh_chunked():
        d = kvh1750.Decoder(1000.0)
        for i in range(0, len(kvh), chunk):
            d.feed(kvh[i:i + chunk])

    out = {
        "frames": n,
        "kvh1750_frames_per_s": _median_rate(lambda: kvh1750.Decoder(1000.0).feed(kvh), n,
                                             args.repeats),
        "kvh1750_chunked_4096B_frames_per_s": _median_rate(kvh_chunked, n, args.repeats),
        "kvh1750_damaged_1e-4_frames_per_s": _median_rate(
            lambda: kvh1750.Decoder(1000.0).feed(damaged), n, args.repeats),
        "stim300_frames_per_s": _median_rate(lambda: stim300.Decoder(1000.0).feed(stim), n,
                                             args.repeats),
        "canimu_samples_per_s": _median_rate(
            lambda: can_imu_codec.Decoder(1000.0).feed(msgs), n_can, args.repeats),
        "kvh1750_encode_frames_per_s": _median_rate(
            lambda: kvh1750.encode(dtheta, dv, 1000.0), n, args.repeats),
        "target_kvh1750_frames_per_s": 2_000_000,
    }
    out["kvh1750_meets_target"] = out["kvh1750_frames_per_s"] >= 2_000_000
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()

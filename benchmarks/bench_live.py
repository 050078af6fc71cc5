"""Extra CPU of Rerun streaming at 1000 Hz in real time, against the same loop without it.

A real-time loop delivers 1000 Hz IMU batches every 10 ms (as the runner does with
``--speed 1``) plus table, health and filter-estimate rows at 10 Hz. We measure this
process's CPU time (all threads: the Rerun workers included) over the run, once with no
live view and once with the file sink plus a loopback viewer server (``--serve``).
Prints JSON: CPU percent of one core for each, and the difference (target <= 10 %).
"""

from __future__ import annotations

import json
import sys
import tempfile
import time

import numpy as np

from bench.live import LiveView
from drivers.imu.base import ImuBatch, ImuHealth

RATE_HZ = 1000.0
BATCH = 10


def run(seconds: float, sink: str | None) -> float:
    """CPU percent of one core used over ``seconds`` of real-time streaming."""
    rng = np.random.default_rng(1)
    with tempfile.TemporaryDirectory() as tmp:
        view = LiveView(tmp, sink=sink) if sink is not None else None
        cpu0, wall0 = time.process_time(), time.monotonic()
        k = 0
        next_t = wall0
        while time.monotonic() - wall0 < seconds:
            idx = np.arange(k * BATCH, (k + 1) * BATCH, dtype=np.int64)
            batch = ImuBatch(idx, rng.normal(0, 1e-6, (BATCH, 3)),
                             np.tile([0.0, 9.8 / RATE_HZ, 0.0], (BATCH, 1)),
                             np.full(BATCH, 0x77, np.uint8), idx % 128,
                             np.full(BATCH, 25.0), RATE_HZ)
            t = batch.time_s[-1]
            if view is not None:
                view.log_imu(batch)
                if k % 10 == 0:
                    view.log_table(t, 1, 10.0, 10.0, 0.0)
                    view.log_table(t, 2, 0.0, 0.0, 0.0)
                    view.log_health(t, ImuHealth(frames=int(idx[-1] + 1)))
                    view.log_estimates(t, "accel_bias_ug", "xyz", rng.normal(size=3),
                                       np.ones(3))
                    view.log_attitude(t, np.eye(3))
            k += 1
            next_t += BATCH / RATE_HZ
            time.sleep(max(0.0, next_t - time.monotonic()))
        if view is not None:
            view.close()
        cpu = time.process_time() - cpu0
        wall = time.monotonic() - wall0
    return 100.0 * cpu / wall


def main() -> None:
    seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 20.0
    repeats = int(sys.argv[2]) if len(sys.argv) > 2 else 3
    base = [run(seconds, None) for _ in range(repeats)]
    file_only = [run(seconds, "none") for _ in range(repeats)]
    served = [run(seconds, "serve") for _ in range(repeats)]
    med = lambda xs: float(np.median(xs))
    print(json.dumps({
        "benchmark": "rerun_streaming_cpu", "rate_hz": RATE_HZ, "seconds": seconds,
        "repeats": repeats,
        "cpu_pct_without_rerun": med(base),
        "cpu_pct_file_sink": med(file_only),
        "cpu_pct_file_and_viewer": med(served),
        "extra_cpu_pct_file_sink": med(file_only) - med(base),
        "extra_cpu_pct_file_and_viewer": med(served) - med(base),
        "target_extra_cpu_pct": 10.0,
    }, indent=2))


if __name__ == "__main__":
    main()

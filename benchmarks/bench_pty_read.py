"""Sustained pty reading of a 1000 Hz kvh1750 IMU in real time (target: no loss, reader
CPU < 10 % of one core). The emulator runs in its own process (``bench sim serve imu``);
this process only reads, so ``time.process_time`` is the reader's CPU.

    python benchmarks/bench_pty_read.py [--seconds 60] [--rate 1000] [--window 5]

Prints JSON: counts, and the median / max CPU fraction over windows of ``--window`` s.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time

from drivers.imu import open_imu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--rate", type=int, default=1000)
    ap.add_argument("--window", type=float, default=5.0)
    args = ap.parse_args()
    server = subprocess.Popen(
        [sys.executable, "-m", "bench", "sim", "serve", "imu", "--protocol", "kvh1750",
         "--pty", "--rate", str(args.rate), "--speed", "1", "--seconds", str(args.seconds)],
        stdout=subprocess.PIPE, text=True)
    try:
        port = server.stdout.readline().strip()
        imu = open_imu("kvh1750", port, rate_hz=args.rate)
        n_slots = int(args.seconds * args.rate)
        windows, samples, last = [], 0, -1
        with imu:
            imu.configure(args.rate)
            t0 = w_wall = time.monotonic()
            w_cpu = time.process_time()
            while last < n_slots - 1:
                try:
                    batch = imu.read(2.0)
                except EOFError:
                    break
                samples += len(batch)
                if len(batch):
                    last = int(batch.index[-1])
                now = time.monotonic()
                if now - w_wall >= args.window:
                    cpu = time.process_time()
                    windows.append((cpu - w_cpu) / (now - w_wall))
                    w_wall, w_cpu = now, cpu
            wall = time.monotonic() - t0
            h = imu.health
    finally:
        server.terminate()
        server.wait(5)
    out = {
        "rate_hz": args.rate, "seconds": args.seconds, "wall_s": wall,
        "samples": samples, "slots": last + 1, "lost_samples": h.lost_samples,
        "crc_errors": h.crc_errors, "resyncs": h.resyncs,
        "reader_cpu_fraction_median": statistics.median(windows) if windows else None,
        "reader_cpu_fraction_max": max(windows) if windows else None,
        "windows": len(windows), "target_cpu_fraction": 0.10,
    }
    out["meets_target"] = bool(out["lost_samples"] == 0 and samples == n_slots
                               and windows and out["reader_cpu_fraction_median"] < 0.10)
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()

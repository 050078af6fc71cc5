"""Extra CPU of Rerun streaming in a real run: `bench run spin-check --sim --speed 1` at
1000 Hz, with the recording only (always written) and with a loopback viewer server
(`--serve`) on top. CPU is the bench process's user+system time over its wall time
(the viewer server is a separate process and is not counted). Prints JSON medians."""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np


def one_run(serve: bool) -> tuple[float, float]:
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "bench", "run", "spin-check", "--sim", "--speed", "1",
               "--set", "imu.rate_hz=1000", "--out", f"{tmp}/run"]
        if serve:
            cmd.append("--serve")
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.monotonic()
        subprocess.run(cmd, check=True, capture_output=True, timeout=300)
        wall = time.monotonic() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return 100.0 * cpu / wall, wall


def main() -> None:
    repeats = int(sys.argv[1]) if len(sys.argv) > 1 else 3
    plain, served = [], []
    for _ in range(repeats):
        plain.append(one_run(False))
        served.append(one_run(True))
    med = lambda rows, i: float(np.median([r[i] for r in rows]))
    print(json.dumps({
        "benchmark": "rerun_streaming_cpu_full_run", "procedure": "spin-check",
        "rate_hz": 1000, "speed": 1, "repeats": repeats,
        "cpu_pct_recording_only": med(plain, 0), "wall_s_recording_only": med(plain, 1),
        "cpu_pct_with_viewer": med(served, 0), "wall_s_with_viewer": med(served, 1),
        "extra_cpu_pct_for_viewer_streaming": med(served, 0) - med(plain, 0),
        "target_extra_cpu_pct": 10.0,
    }, indent=2))


if __name__ == "__main__":
    main()

"""Wall time of `bench run nav-trial --sim` (615 s alignment + 3.3 h at 200 Hz, through the
wire by default), JSON median.

Usage: python benchmarks/bench_nav_trial.py [--repeats N] [extra bench run args, e.g.
--set sim.transport=direct]. Target <= 60 s wall. Prints one JSON object: median wall
time, samples per wall second, exit codes, and the last run's status, IMU health and
largest velocity errors (so a fast but broken run cannot pass for a result).
For both legs of `compare`, see benchmarks/bench_compare.py.
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def main() -> int:
    args = sys.argv[1:]
    repeats = 3
    if "--repeats" in args:
        i = args.index("--repeats")
        repeats = int(args[i + 1])
        del args[i:i + 2]
    walls, codes, res = [], [], {}
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as out:
            cmd = [sys.executable, "-m", "bench", "run", "nav-trial", "--sim", "-q", "--out",
                   out, *args]
            t0 = time.perf_counter()
            codes.append(subprocess.run(cmd, capture_output=True).returncode)
            walls.append(time.perf_counter() - t0)
            try:
                res = json.loads((Path(out) / "result.json").read_text())
            except (OSError, ValueError):
                res = {"status": "no result"}
    med = statistics.median(walls)
    samples = (res.get("imu") or {}).get("samples", 0)
    nav = res.get("navigation") or {}
    print(json.dumps({"benchmark": "nav-trial", "args": args, "repeats": repeats,
                      "median_wall_s": med, "wall_s": walls, "exit_codes": codes,
                      "target_s": 60.0, "status": res.get("status"),
                      "reason": res.get("reason"), "imu": res.get("imu"),
                      "samples_per_wall_s": samples / med if med else None,
                      "max_abs_velocity_error_mps": nav.get("max_abs_velocity_error_mps")}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

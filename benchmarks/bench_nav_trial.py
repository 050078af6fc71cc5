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
import sys

from bench.simulate import repeats_arg, timed_runs


def main() -> int:
    repeats, args = repeats_arg(sys.argv[1:])
    walls, codes, res = timed_runs("nav-trial", args, repeats)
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

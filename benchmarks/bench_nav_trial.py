"""Wall time of `bench run nav-trial --sim` (3.3 h at 200 Hz, through the wire), JSON median.

Usage: python benchmarks/bench_nav_trial.py [--repeats N] [--compare] [extra bench args]
Target: nav-trial <= 60 s wall; with --compare (both legs in parallel) <= 90 s wall.
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import tempfile
import time


def main() -> int:
    args = sys.argv[1:]
    repeats = 3
    if "--repeats" in args:
        i = args.index("--repeats")
        repeats = int(args[i + 1])
        del args[i:i + 2]
    compare = "--compare" in args
    if compare:
        args.remove("--compare")
    walls, codes = [], []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as out:
            if compare:
                cmd = [sys.executable, "-m", "procedures.compare", out, "--sim", *args]
            else:
                cmd = [sys.executable, "-m", "bench", "run", "nav-trial", "--sim", "--out",
                       out, *args]
            t0 = time.perf_counter()
            codes.append(subprocess.run(cmd, capture_output=True).returncode)
            walls.append(time.perf_counter() - t0)
    print(json.dumps({"benchmark": "compare" if compare else "nav-trial",
                      "repeats": repeats, "median_wall_s": statistics.median(walls),
                      "wall_s": walls, "exit_codes": codes,
                      "target_s": 90.0 if compare else 60.0}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

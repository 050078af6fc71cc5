"""Wall time of `bench run self-calibration --sim` through the wire (615 s at 200 Hz).
Target <= 15 s. Prints JSON with the median of N runs: python benchmarks/bench_run_selfcal.py [N]"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import tempfile
import time


def main(n: int = 3) -> None:
    walls = []
    for _ in range(n):
        with tempfile.TemporaryDirectory() as d:
            t0 = time.perf_counter()
            p = subprocess.run([sys.executable, "-m", "bench", "run", "self-calibration",
                                "--sim", "--out", d, "-q"], capture_output=True, text=True)
            walls.append(time.perf_counter() - t0)
            if p.returncode != 0:
                raise SystemExit(f"run failed ({p.returncode}): {p.stderr.strip()}")
    print(json.dumps({"benchmark": "bench run self-calibration --sim (wire)", "runs": n,
                      "median_wall_s": statistics.median(walls), "target_wall_s": 15.0,
                      "walls_s": walls}))


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 3)

"""`bench run self-calibration --sim` over can-imu + cia402 against kvh1750 + scpi-table,
alternated in one run (medians of N >= 3): wall time and the CPU time of the bench
process (user + sys). Target: can-imu + cia402 / kvh1750 + scpi-table <= 1.5.

    python benchmarks/bench_protocol_ratio.py [N]
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

from _common import cpu_model

PAIRS = {"kvh1750+scpi-table": [],
         "can-imu+cia402": ["--set", "imu.protocol=can-imu", "--set", "table.protocol=cia402"]}


def one(extra: list[str]) -> tuple[float, float]:
    with tempfile.TemporaryDirectory() as d:
        before = os.times()
        t0 = time.perf_counter()
        p = subprocess.run([sys.executable, "-m", "bench", "run", "self-calibration", "--sim",
                            "-q", "--out", d, *extra], capture_output=True, text=True)
        wall = time.perf_counter() - t0
        after = os.times()
        if p.returncode != 0:
            raise SystemExit(f"run failed ({p.returncode}): {p.stderr.strip()[-500:]}")
    cpu = (after.children_user - before.children_user
           + after.children_system - before.children_system)
    return wall, cpu


def main(n: int = 3) -> None:
    n = max(n, 3)
    walls: dict[str, list[float]] = {k: [] for k in PAIRS}
    cpus: dict[str, list[float]] = {k: [] for k in PAIRS}
    for _ in range(n):
        for name, extra in PAIRS.items():
            w, c = one(extra)
            walls[name].append(w)
            cpus[name].append(c)
    med = {k: (statistics.median(walls[k]), statistics.median(cpus[k])) for k in PAIRS}
    a, b = med["can-imu+cia402"], med["kvh1750+scpi-table"]
    print(json.dumps({"benchmark": "self-calibration --sim, can-imu+cia402 / kvh1750+scpi-table",
                      "cpu_model": cpu_model(), "runs": n, "walls_s": walls, "cpu_s": cpus,
                      "ratio_wall": a[0] / b[0], "ratio_cpu": a[1] / b[1],
                      "target_ratio": 1.5}, indent=2))


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 3)

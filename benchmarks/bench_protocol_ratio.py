"""`bench run self-calibration --sim` over can-imu + cia402 against kvh1750 + scpi-table,
alternated in one run (medians of N >= 3): wall time and the CPU time of the bench
process (user + sys). Target: can-imu + cia402 / kvh1750 + scpi-table <= 1.5. Each run
is then replayed (``bench replay``), and the replays' ratio printed too: a CAN recording's
candump log against a serial recording's bytes.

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


def _timed(cmd: list[str]) -> tuple[float, float]:
    """(wall s, CPU s of the command and its children) of one ``bench`` command."""
    before = os.times()
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "bench", *cmd], capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = os.times()
    if p.returncode != 0:
        raise SystemExit(f"{cmd[0]} failed ({p.returncode}): {p.stderr.strip()[-500:]}")
    return wall, (after.children_user - before.children_user
                  + after.children_system - before.children_system)


def one(extra: list[str]) -> tuple[float, float, float, float]:
    """(wall, CPU) of the run, then of its replay."""
    with tempfile.TemporaryDirectory() as d:
        run = _timed(["run", "self-calibration", "--sim", "-q", "--out", f"{d}/run", *extra])
        replay = _timed(["replay", f"{d}/run", "--out", f"{d}/replay"])
    return (*run, *replay)


def main(n: int = 3) -> None:
    n = max(n, 3)
    walls: dict[str, list[float]] = {k: [] for k in PAIRS}
    cpus: dict[str, list[float]] = {k: [] for k in PAIRS}
    replay_walls: dict[str, list[float]] = {k: [] for k in PAIRS}
    replay_cpus: dict[str, list[float]] = {k: [] for k in PAIRS}
    for _ in range(n):
        for name, extra in PAIRS.items():
            w, c, rw, rc = one(extra)
            walls[name].append(w)
            cpus[name].append(c)
            replay_walls[name].append(rw)
            replay_cpus[name].append(rc)

    def ratio(of: dict[str, list[float]]) -> float:
        return statistics.median(of["can-imu+cia402"]) / statistics.median(
            of["kvh1750+scpi-table"])

    print(json.dumps({"benchmark": "self-calibration --sim, can-imu+cia402 / kvh1750+scpi-table",
                      "cpu_model": cpu_model(), "runs": n, "walls_s": walls, "cpu_s": cpus,
                      "ratio_wall": ratio(walls), "ratio_cpu": ratio(cpus),
                      "target_ratio": 1.5, "replay_walls_s": replay_walls,
                      "replay_cpu_s": replay_cpus, "replay_ratio_wall": ratio(replay_walls),
                      "replay_ratio_cpu": ratio(replay_cpus)}, indent=2))


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 3)

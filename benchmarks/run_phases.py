"""Where a wire run's loop spends its wall time: while a move is pending (the lockstep
lets the world run only the lead ahead of the host, so the two hand over every few
dozen samples) or in the dwells (the world may run up to the next step). Runs one
``bench`` command in this process and prints one JSON object: wall and main-thread CPU
seconds, IMU samples and reads of each phase, and microseconds per sample.

    python benchmarks/run_phases.py run nav-trial --sim -q --out DIR
"""

from __future__ import annotations

import json
import sys
import time

from _common import cpu_model

import bench.runner as runner_module
from bench.cli import main as bench_main


def main() -> None:
    phases = {p: {"wall_s": 0.0, "cpu_s": 0.0, "reads": 0, "samples": 0}
              for p in ("moving", "dwell")}
    last: dict = {}
    read = runner_module.Runner._read

    def timed_read(self, silence_s):
        now, cpu = time.perf_counter(), time.thread_time()
        if last:
            ph = phases["moving" if last["pending"] else "dwell"]
            ph["wall_s"] += now - last["t"]
            ph["cpu_s"] += cpu - last["cpu"]
            ph["reads"] += 1
            ph["samples"] += self._received - last["received"]
        last.update(t=now, cpu=cpu, pending=bool(self._pending), received=self._received)
        return read(self, silence_s)

    runner_module.Runner._read = timed_read
    t0 = time.perf_counter()
    code = bench_main(sys.argv[1:])
    for ph in phases.values():
        ph["us_per_sample"] = 1e6 * ph["wall_s"] / max(ph["samples"], 1)
        ph["cpu_us_per_sample"] = 1e6 * ph["cpu_s"] / max(ph["samples"], 1)
    print(json.dumps({"cpu_model": cpu_model(), "command": sys.argv[1:], "exit": code,
                      "wall_s": time.perf_counter() - t0, "phases": phases}, indent=1), flush=True)


if __name__ == "__main__":
    main()

"""Where the main thread's CPU goes in one ``bench`` command run in this process: the
thread CPU (``time.thread_time``) and the wall time inside each of a list of functions
(outermost call only, so nested ones are not counted twice within one function), as
JSON, with the main thread's total CPU and the share the list leaves unaccounted.

    python benchmarks/run_cpu_split.py run nav-trial --sim -q --out DIR
"""

from __future__ import annotations

import functools
import importlib
import json
import sys
import threading
import time

from _common import cpu_model

from bench.cli import main as bench_main

TARGETS = [
    ("drivers.imu.serial_imu", "SerialImu", "_read_chunk"),
    ("drivers.imu.framing", "FramedDecoder", "feed"),
    ("bench.recorder", "Recorder", "write_bytes"),
    ("bench.runner", "Runner", "_read"),
    ("bench.runner", "Runner", "_consume"),
    ("procedures.nav_trial", "TrialChain", "feed"),
    ("procedures.nav_trial_navigation", "NavigationChain", "_record"),
    ("bench.live", "LiveView", "log_imu"),
    ("bench.run_monitor", "RunMonitor", "update"),
    ("drivers.table.scpi", "ScpiTable", "exchange"),
    ("bench.runner", "Runner", "_check_moves"),
    ("bench.runner", "Runner", "_issue_due"),
    ("bench.runner", "Runner", "_hold"),
    ("bench.runner", "Runner", "_handle"),
    ("drivers.sim.lockstep", "HostClock", "advance"),
    ("bench.runner", "Runner", "_execute"),
    ("bench.session", "_Run", "finish"),
    ("bench.session", "_Run", "execute"),
    ("bench.hardware.simulated", "SimHardware", "__enter__"),
    ("bench.hardware.simulated", "SimHardware", "__exit__"),
    ("drivers.imu.serial_imu", "SerialImu", "configure"),
    ("bench.runner", "Runner", "_take_lead"),
    ("bench.runner", "Runner", "stop_all"),
]


def main() -> None:
    main_thread = threading.main_thread()
    figures: dict[str, dict[str, float]] = {}
    for module_name, cls_name, attr in TARGETS:
        cls = getattr(importlib.import_module(module_name), cls_name)
        key = f"{cls_name}.{attr}"
        figures[key] = {"cpu_s": 0.0, "wall_s": 0.0, "calls": 0}
        depth = [0]

        def wrap(fn, fig=figures[key], depth=depth):
            @functools.wraps(fn)
            def timed(*args, **kwargs):
                if threading.current_thread() is not main_thread or depth[0]:
                    return fn(*args, **kwargs)
                depth[0] += 1
                c0, w0 = time.thread_time(), time.perf_counter()
                try:
                    return fn(*args, **kwargs)
                finally:
                    fig["cpu_s"] += time.thread_time() - c0
                    fig["wall_s"] += time.perf_counter() - w0
                    fig["calls"] += 1
                    depth[0] -= 1
            return timed

        setattr(cls, attr, wrap(getattr(cls, attr)))
    c0, w0 = time.thread_time(), time.perf_counter()
    code = bench_main(sys.argv[1:])
    total = {"cpu_s": time.thread_time() - c0, "wall_s": time.perf_counter() - w0}
    print(json.dumps({"cpu_model": cpu_model(), "command": sys.argv[1:], "exit": code,
                      "main_thread": total,
                      "functions": {k: {n: round(v, 3) for n, v in f.items()}
                                    for k, f in figures.items()}}, indent=1), flush=True)


if __name__ == "__main__":
    main()

"""How far a first spin-check on an empty numba cache can get towards a warm one: the
floor that its compile work sets on 2 cores, beside the measured ratio; prints one JSON
object.

A first ``bench run spin-check --sim`` does all a warm one does, except loading the
compiled kernels from the cache, and compiles every kernel it calls: the world's
(``_world_loop._run`` and its helpers), the kvh1750 decoder's and the simulated IMU's
encoder's. However those compiles are spread over the cores, its wall time is at least

    (warm CPU - the warm run's cache loads of the decoder and encoder + compile CPU) / cores

where the compile CPU of each kernel is measured alone, in a fresh process on an empty
cache (bench_compile.py's cases ``world``, ``decoder``, ``encoder``: the seconds numba
spends compiling, without its registries' set-up, which a run pays once more), and the
cache loads in a fresh process on the warm cache. ``floor_over_warm`` is that over the
warm run's wall time, to set beside #12's target of 2.5 and the measured
``cold_over_warm`` (bench_runner_ratios.cold_warm) of the same sitting.

    python benchmarks/bench_cold_bound.py [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile

from _common import cpu_model
from bench_compile import ROOT, _one
from bench_runner_ratios import CHILD_ENV, cold_warm

TARGET = 2.5
CASES = ("world", "decoder", "encoder")
_LOADS = r'''
import json, time
from drivers.imu import load_decoder
from drivers.sim.kernels import _init_numba, load_encoder
_init_numba()  # a warm run sets numba up too, outside the loads
c0 = time.process_time()
load_decoder("kvh1750")
load_encoder("kvh1750")
print(json.dumps({"loads_cpu_s": time.process_time() - c0}))
'''


def _loads_s() -> float:
    """CPU seconds of loading the decoder's and the encoder's kernels from a warm cache,
    in a fresh process (the cache made first)."""
    with tempfile.TemporaryDirectory(prefix="bench-cold-") as cache:
        env = dict(CHILD_ENV, NUMBA_CACHE_DIR=cache,
                   PYTHONPATH=os.pathsep.join(p for p in (str(ROOT), CHILD_ENV.get(
                       "PYTHONPATH")) if p))
        for _ in range(2):  # compile into the cache, then load from it
            out = subprocess.run([sys.executable, "-c", _LOADS], env=env, cwd=ROOT,
                                 capture_output=True, text=True, timeout=600, check=True)
    return float(json.loads(out.stdout.splitlines()[-1])["loads_cpu_s"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    cpus = len(os.sched_getaffinity(0))
    compile_s = {c: statistics.median(sum(_one(c)["compiled_s"].values())
                                      for _ in range(args.repeats)) for c in CASES}
    loads = statistics.median(_loads_s() for _ in range(args.repeats))
    measured = cold_warm(args.repeats)
    floor_wall = (measured["warm_cpu_s"] - loads + sum(compile_s.values())) / cpus
    print(json.dumps({
        "benchmark": "first spin-check on an empty numba cache: its compile floor",
        "cpu_model": cpu_model(), "cpus": cpus, "repeats": args.repeats,
        "compile_cpu_s": {c: round(v, 3) for c, v in compile_s.items()},
        "warm_cache_loads_cpu_s": round(loads, 3),
        "warm_wall_s": round(measured["warm_wall_s"], 3),
        "warm_cpu_s": round(measured["warm_cpu_s"], 3),
        "cold_wall_s": round(measured["cold_wall_s"], 3),
        "floor_cold_wall_s": round(floor_wall, 3),
        "floor_over_warm": round(floor_wall / measured["warm_wall_s"], 2),
        "cold_over_warm": round(measured["cold_over_warm_wall"], 2),
        "target_cold_over_warm": TARGET,
        "runs": measured["all"],
    }, indent=1))


if __name__ == "__main__":
    main()

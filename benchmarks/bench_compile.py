"""What a first run compiles: each compiled loop's numba compile on an empty cache, in a
fresh process per case, as JSON (medians of --repeats).

Cases: the world kernel (``drivers.sim.kernels.main``, in one process), the kvh1750
decoder, the simulated IMU's kvh1750 encoder (``encoder``, not in the default list), the
strapdown (``navigate`` both ways), and the chains of a direct self-calibration (216 s of
path) and of a direct 19-position calibration. For each case:
wall and CPU seconds of the process's work, and the compile seconds of every compiled
function it compiled first-hand (nested compiles included in their caller's figure).

    python benchmarks/bench_compile.py [--repeats R] [--cases a,b]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from _common import cpu_model

ROOT = Path(__file__).resolve().parent.parent
SHORT_SELFCAL = {"calibration_s": 150.0, "fine_alignment_s": 66.25, "fine_turns": 2,
                 "coarse_s": 129.3}

_PROBE = r'''
import json, sys, time, tempfile
from pathlib import Path
from numba.core import event
stack, top = [], {}

class Listener(event.Listener):
    def on_start(self, ev):
        stack.append(time.perf_counter())

    def on_end(self, ev):
        took = time.perf_counter() - stack.pop()
        if not stack:
            f = ev.data["dispatcher"].py_func
            name = f.__module__ + "." + f.__qualname__
            top[name] = top.get(name, 0.0) + took

event.register("numba:compile", Listener())
case = sys.argv[1]
t0, c0 = time.perf_counter(), time.process_time()
if case == "world":
    from drivers.sim import kernels
    kernels.main()
elif case == "decoder":
    from drivers.imu import load_decoder
    load_decoder("kvh1750")
elif case == "encoder":
    from drivers.sim.kernels import load_encoder
    load_encoder("kvh1750")
elif case == "strapdown":
    import numpy as np
    from bench.nav.strapdown import NavState, navigate
    dth, dv = np.full((10, 3), 1e-6), np.full((10, 3), 1e-3)
    s = NavState(np.eye(3), np.zeros(3), 0.6, 2.0, 10.0)
    navigate(s, dth, dv, 200.0)
    navigate(s, dth, dv, 200.0, reverse=True)
else:
    from drivers.sim.world import World
    from drivers.sim.scenario import SimSettings
    World(SimSettings.from_config(None)).step(1)  # the world first: not this case's
    t0, c0 = time.perf_counter(), time.process_time()
    top.clear()
    from bench.session import run_session
    with tempfile.TemporaryDirectory() as tmp:
        run_session(case, Path(tmp) / "run", sets=json.loads(sys.argv[2]), sim=True,
                    quiet=True)
print(json.dumps({"wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0,
                  "compiled_s": top}))
'''


def _sets(case: str) -> list[str]:
    sets = ["sim.transport=direct"]
    if case == "self-calibration":
        sets += [f"procedure.self-calibration.{k}={v:g}" for k, v in SHORT_SELFCAL.items()]
    return sets


def _one(case: str) -> dict:
    with tempfile.TemporaryDirectory(prefix="bench-compile-") as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH"))
                                            if p)
        out = subprocess.run([sys.executable, "-c", _PROBE, case, json.dumps(_sets(case))],
                             env=env, cwd=ROOT, capture_output=True, text=True, timeout=600,
                             check=True).stdout
    return json.loads(out.splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--cases", default="world,decoder,strapdown,self-calibration,"
                                       "calibration-19pos")
    args = ap.parse_args()
    out: dict = {"benchmark": "first-run compile", "cpu_model": cpu_model(),
                 "cpus": len(os.sched_getaffinity(0)), "repeats": args.repeats,
                 "cases": {}}
    for case in args.cases.split(","):
        runs = [_one(case) for _ in range(args.repeats)]
        names = sorted({n for r in runs for n in r["compiled_s"]},
                       key=lambda n: -statistics.median(r["compiled_s"].get(n, 0.0)
                                                        for r in runs))
        out["cases"][case] = {
            "wall_s": statistics.median(r["wall_s"] for r in runs),
            "cpu_s": statistics.median(r["cpu_s"] for r in runs),
            "compiled_s": {n: round(statistics.median(r["compiled_s"].get(n, 0.0)
                                                      for r in runs), 3) for n in names},
        }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()

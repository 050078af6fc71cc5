"""What a simulated wire nav-trial's record costs: the same run with and without it, in
one invocation; prints one JSON object.

A run keeps a Rerun recording (the IMU block means, and each IMU second the health,
the estimates, the attitude, the navigation errors and the table's readings, for which
the runner asks the table once an IMU second while an axis moves) and a report with its
figures. A campaign case that keeps no run directory (``result_only``) does neither,
and its result is the same. The difference between the two is what the record costs;
what is left is the runner, the wire and the math. Both run in fresh interpreters
(``run_session`` in ``python -c``), alternated, and are measured by the CPU of the
process and its children (the simulated devices' process); the strapdown kernel is the
unit, as in bench_runner_ratios.py, whose environment (Python's bytecode cache on) the
children get.

    python benchmarks/bench_recording_cost.py [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile

from _common import cpu_model
from bench_runner_ratios import LOADED, StrapdownProbe, timed

_RUN = """
import sys
from bench.session import run_session
code, _ = run_session("nav-trial", sys.argv[1], sim=True, quiet=True,
                      result_only=sys.argv[2] == "1", sets=sys.argv[3:])
sys.exit(code)
"""


def one(result_only: bool) -> tuple[float, float, int]:
    """(wall s, CPU s, samples) of one nav-trial, with or without its record."""
    with tempfile.TemporaryDirectory() as d:
        out = os.path.join(d, "run")
        args = [sys.executable, "-c", _RUN, out, "1" if result_only else "0", *LOADED[1::2]]
        wall, cpu, code = timed(args)
        if code != 0:
            raise SystemExit(f"nav-trial (result_only={result_only}) failed: exit {code}")
        with open(os.path.join(out, "result.json")) as f:
            samples = int(json.load(f)["imu"]["samples"])
    return wall, cpu, samples


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args()
    probe = StrapdownProbe(3)
    rows: dict[str, list[tuple[float, float, int]]] = {"with_record": [], "without": []}
    kernel = []
    for _ in range(args.repeats):
        for name, ro in (("with_record", False), ("without", True)):
            rows[name].append(one(ro))
        probe.prepare(rows["without"][-1][2])
        kernel.append(probe.measure())
    k = statistics.median(kernel)
    out: dict = {"benchmark": "record cost", "cpu_model": cpu_model(), "cpus": os.cpu_count(),
                 "repeats": args.repeats, "strapdown_per_sample_us": k * 1e6}
    for name, r in rows.items():
        cpu = statistics.median(c for _, c, _ in r)
        samples = r[-1][2]
        out[name] = {"wall_s": statistics.median(w for w, _, _ in r), "cpu_s": cpu,
                     "samples": samples, "cpu_per_sample_over_strapdown": cpu / samples / k,
                     "all": [[round(w, 3), round(c, 3)] for w, c, _ in r]}
    out["record_cpu_s"] = out["with_record"]["cpu_s"] - out["without"]["cpu_s"]
    out["record_share"] = out["record_cpu_s"] / out["with_record"]["cpu_s"]
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()

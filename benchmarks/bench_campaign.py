"""Campaign engine: scaling from 1 to 2 workers, and the per-case overhead; prints JSON.

The same campaign (``--cases`` self-calibration cases, realistic, direct) runs on a
LocalCluster of 1 worker, then of 2, each into a fresh directory. Per run:
``run_s``, from the first submission to the last case recorded (the cluster's start and
the workers' kernel warm-up are ``cluster_s``, outside it); ``compute_s``, the sum of the
cases' own wall times on their workers; ``bookkeeping_s``, the client's time recording
results and the table. Figures:

- ``speedup`` = run_s(1 worker) / run_s(2 workers), the target >= 1.8;
- ``overhead_fraction`` = (workers x run_s - compute_s) / compute_s: everything a case
  costs beyond its own compute (scheduling, transfer, bookkeeping, idle tail), target
  <= 0.05.

    python benchmarks/bench_campaign.py [--cases 8] [--procedure self-calibration]
"""

from __future__ import annotations

import argparse
import io
import json
import os
import tempfile
import time
from pathlib import Path as FsPath

from _common import cpu_model


def run_once(procedure: str, scenario: str, cases: int, workers: int, root: FsPath) -> dict:
    from bench.campaign.engine import run_campaign
    from bench.campaign.spec import parse_spec, validate
    from bench.campaign.table import read_table

    spec = parse_spec({"procedure": procedure, "seeds": {"first": 1, "count": cases},
                       "set": {"sim.scenario": scenario}}, "bench_campaign")
    out = root / f"w{workers}"
    load0 = os.getloadavg()[0]
    summary = run_campaign(spec, validate(spec), out, workers=workers, stream=io.StringIO())
    table = read_table(out / "cases.parquet")
    walls = table.column("wall_s").to_pylist()
    compute = float(sum(walls))
    cpu = float(sum(table.column("cpu_s").to_pylist()))
    return {"workers": workers, "cluster_s": summary["cluster_s"], "run_s": summary["run_s"],
            "compute_s": compute, "cpu_s": cpu, "bookkeeping_s": summary["bookkeeping_s"],
            "median_case_s": sorted(walls)[len(walls) // 2],
            "overhead_fraction": (workers * summary["run_s"] - compute) / compute,
            "bookkeeping_fraction": summary["bookkeeping_s"] / compute,
            "completed": summary["completed"], "load_avg_1min": [load0, os.getloadavg()[0]]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=8)
    ap.add_argument("--procedure", default="self-calibration")
    ap.add_argument("--scenario", default="realistic")
    args = ap.parse_args()
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="bench-campaign-") as tmp:
        runs = [run_once(args.procedure, args.scenario, args.cases, w, FsPath(tmp))
                for w in (1, 2)]
    one, two = runs
    print(json.dumps({
        "cpu": cpu_model(), "cores": os.cpu_count(), "procedure": args.procedure,
        "scenario": args.scenario, "cases": args.cases, "runs": runs,
        "speedup_2_over_1": one["run_s"] / two["run_s"],
        "overhead_fraction_2_workers": two["overhead_fraction"],
        "bookkeeping_fraction_2_workers": two["bookkeeping_fraction"],
        "wall_s": time.perf_counter() - t0}, indent=1))


if __name__ == "__main__":
    main()

"""How far the nav-trial's CPU per sample is from its floor; prints one JSON object.

``cpu_per_sample_over_strapdown`` (bench_runner_ratios.py) counts every process of a
``bench run nav-trial --sim``: the bench, its simulated devices and the recording's
writer. Part of that is no runner's overhead: the replay of the same run (decoding, the
chain, the report, start-up), the simulated world and its IMU emulator (the device
process) and the writing of recording.rrd (the writer child) are all done by a run with
no runner overhead at all. Their sum, per sample, over the strapdown kernel's time per
sample, is the floor of that ratio; what the run costs above it is the runner's.

Each repeat: one run, its processes' CPU from /proc (polled every 0.05 s: the last
tens of ms of a process may be missed), then the replay of that run (its CPU from
getrusage), with the strapdown kernel measured right before and after.

    python benchmarks/bench_cpu_floor.py [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

from _common import cpu_model
from bench_runner_ratios import CHILD_ENV, LOADED, StrapdownProbe, bench, timed
from thread_cpu import _threads

POLL_S = 0.05


def run_processes(cmd: list[str]) -> tuple[float, dict[str, float]]:
    """(wall s, CPU s of the bench, its device process and its writer child)."""
    import subprocess

    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env=CHILD_ENV)
    seen: dict[tuple[int, int], dict] = {}
    while proc.poll() is None:
        _threads(proc.pid, seen)
        time.sleep(POLL_S)
    wall = time.monotonic() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)}: exit {proc.returncode}")
    per_pid: dict[int, float] = {}
    first: dict[int, float] = {}
    for (pid, _), row in seen.items():
        per_pid[pid] = per_pid.get(pid, 0.0) + row["cpu_s"]
        first[pid] = min(first.get(pid, row["first_seen"]), row["first_seen"])
    children = sorted((p for p in per_pid if p != proc.pid), key=first.__getitem__)
    if len(children) < 2:
        raise SystemExit(f"expected a device process and a writer child, saw {children}")
    # the device process is forked at bring-up, the writer after the run
    return wall, {"bench": per_pid.get(proc.pid, 0.0), "devices": per_pid[children[0]],
                  "writer": sum(per_pid[p] for p in children[1:])}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args()
    probe = StrapdownProbe(5)
    rows = []
    with tempfile.TemporaryDirectory() as d:  # a first run loads every cache
        timed(bench("run", "nav-trial", "--sim", "-q", *LOADED, "--out", f"{d}/warm"))
    for _ in range(args.repeats):
        before = probe.measure() if probe.ready else None
        with tempfile.TemporaryDirectory() as d:
            wall, cpu = run_processes(bench("run", "nav-trial", "--sim", "-q", *LOADED,
                                            "--out", f"{d}/run"))
            samples = int(json.loads(Path(f"{d}/run/result.json").read_text())
                          ["imu"]["samples"])
            probe.prepare(samples)
            after = probe.measure()
            kernel = after if before is None else 0.5 * (before + after)
            _, replay_cpu, code = timed(bench("replay", f"{d}/run", "--out", f"{d}/rep"))
            if code != 0:
                raise SystemExit(f"bench replay failed with exit {code}")
        run_cpu = sum(cpu.values())
        floor = replay_cpu + cpu["devices"] + cpu["writer"]
        rows.append({"samples": samples, "wall_s": round(wall, 2),
                     **{f"{k}_cpu_s": round(v, 2) for k, v in cpu.items()},
                     "replay_cpu_s": round(replay_cpu, 2),
                     "kernel_us_per_sample": round(kernel * 1e6, 4),
                     "run_over_strapdown": round(run_cpu / samples / kernel, 1),
                     "floor_over_strapdown": round(floor / samples / kernel, 1),
                     "runner_overhead_cpu_s": round(run_cpu - floor, 2)})
    keys = ("run_over_strapdown", "floor_over_strapdown", "runner_overhead_cpu_s")
    print(json.dumps({"benchmark": "nav-trial CPU per sample: the run, and its floor",
                      "cpu_model": cpu_model(), "repeats": args.repeats,
                      "medians": {k: statistics.median(r[k] for r in rows) for k in keys},
                      "target_run_over_strapdown": 20.0, "runs": rows}, indent=1))


if __name__ == "__main__":
    main()

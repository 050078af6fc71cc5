"""Simulator throughput on the 3.3 h, 200 Hz rotating case; prints JSON (medians).

Cases:
- ``paper_16pos`` / ``realistic_16pos`` / ``disturbed_16pos``: 16-position rotation
  modulation (improved scheme, 180 deg turns at 30 deg/s and 30 deg/s^2, 30 s dwells)
  for 11880 s; ``disturbed`` adds the swaying, vibrating base with its lever arm;
- ``paper_continuous``: both axes turning continuously (inner 30, outer 20 deg/s).
The world is stepped in chunks of ``--chunk`` samples, as the simulated devices do.
Medians of the wall time and of the stepping thread's CPU time (the figure to compare on
a shared machine, where other processes stretch the wall time).

    .venv/bin/python benchmarks/bench_simulator.py [--repeats 3] [--duration-s 11880]
        [--cases disturbed_16pos,paper_16pos]
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time

from drivers.sim.scenario import SimSettings
from drivers.sim.world import World

SEQUENCE = ["A+", "O-", "A+", "O-", "O-", "A+", "O-", "A+",
            "O+", "A-", "O+", "A-", "A-", "O+", "A-", "O+"]
CASES = ("paper_16pos", "realistic_16pos", "disturbed_16pos", "paper_continuous")


def run_case(case: str, duration_s: float, chunk: int) -> tuple[float, float, int]:
    """Wall time (s), this thread's CPU time (s) and samples for one run of the case."""
    scenario = case.split("_")[0]
    world = World(SimSettings.from_config({"sim": {"scenario": scenario}}))
    total = int(round(duration_s * world.rate_hz))
    commands: list[tuple[int, int, float]] = []  # (sample index, axis, delta_deg)
    if case.endswith("16pos"):
        period_s = 7.0 + 30.0  # 180 deg move at 30/30 takes 7 s
        k, i = 0, 0
        while k < total:
            step = SEQUENCE[i % 16]
            commands.append((k, 1 if step[0] == "A" else 2, 180.0 if step[1] == "+" else -180.0))
            k += int(period_s * world.rate_hz)
            i += 1
    t0, c0 = time.perf_counter(), time.thread_time()
    if case.endswith("continuous"):
        for axis, rate in ((1, 30.0), (2, 20.0)):
            world.set_mode(axis, "Rate")
            world.set_rate(axis, rate)
    done = 0
    ci = 0
    while done < total:
        while ci < len(commands) and commands[ci][0] <= done:
            world.move_by(commands[ci][1], commands[ci][2])
            ci += 1
        nxt = commands[ci][0] if ci < len(commands) else total
        n = min(chunk, nxt - done, total - done)
        world.step(n)
        done += n
    return time.perf_counter() - t0, time.thread_time() - c0, total


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--duration-s", type=float, default=11880.0)
    ap.add_argument("--chunk", type=int, default=10000)
    ap.add_argument("--cases", default=",".join(CASES),
                    help=f"comma-separated subset of {','.join(CASES)}")
    args = ap.parse_args()
    run_case("paper_continuous", 10.0, args.chunk)  # compile / load the numba cache
    out = {"benchmark": "simulator", "duration_s": args.duration_s, "rate_hz": 200,
           "chunk_samples": args.chunk, "repeats": args.repeats,
           "machine": platform.processor() or platform.machine(), "cases": {}}
    cases = [c.strip() for c in args.cases.split(",") if c.strip()]
    unknown = sorted(set(cases) - set(CASES))
    if unknown:
        ap.error(f"unknown case(s) {unknown}, expected some of {list(CASES)}")
    for case in cases:
        walls, cpus = [], []
        for _ in range(args.repeats):
            wall, cpu, samples = run_case(case, args.duration_s, args.chunk)
            walls.append(wall)
            cpus.append(cpu)
        med, med_cpu = statistics.median(walls), statistics.median(cpus)
        out["cases"][case] = {"samples": samples, "median_wall_s": round(med, 4),
                              "median_samples_per_s": round(samples / med),
                              "median_cpu_s": round(med_cpu, 4),
                              "median_samples_per_cpu_s": round(samples / med_cpu)}
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()

"""What a campaign case costs with and without what nobody keeps; prints one JSON object.

A case whose run directory is removed (``keep_raw = false``, the default) runs with
``run_session(result_only=True)``: no Rerun recording, no report figures, direct reads
of at least 20 s of IMU data. This runs the
same direct case both ways in this process, alternated, ``--repeats`` times per
procedure (after one warm-up run), and gives the medians of wall and thread CPU seconds
and their ratio full / result-only. The result.json of the two must be the same but for
``started_at``; the benchmark stops if they are not.

    python benchmarks/bench_case_cost.py [--repeats 5] [--procedures self-calibration,...]
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

from _common import cpu_model

from bench.session import run_session

SETS = ["sim.transport=direct", "sim.scenario=realistic"]


def _timed(procedure: str, out: Path, seed: int, result_only: bool) -> tuple[float, float, dict]:
    t0, c0 = time.perf_counter(), time.thread_time()
    code, result = run_session(procedure, out, sets=SETS, seed=seed, sim=True, quiet=True,
                               result_only=result_only)
    if code != 0:
        raise SystemExit(f"{procedure} seed {seed}: exit {code}: {result.get('reason')}")
    return time.perf_counter() - t0, time.thread_time() - c0, result


def measure(procedure: str, repeats: int, root: Path) -> dict:
    _timed(procedure, root / f"{procedure}-warm", 1, False)
    rows: dict[bool, list[tuple[float, float]]] = {False: [], True: []}
    for k in range(repeats):
        seed = 100 + k
        results = {}
        for result_only in (False, True):
            wall, cpu, results[result_only] = _timed(
                procedure, root / f"{procedure}-{k}-{result_only}", seed, result_only)
            rows[result_only].append((wall, cpu))
        same = {key for key in results[False] if key != "started_at"}
        if any(results[False][key] != results[True].get(key) for key in same):
            raise SystemExit(f"{procedure} seed {seed}: the result-only case differs")
    med = {mode: [statistics.median(c) for c in zip(*r)] for mode, r in rows.items()}
    return {"full_wall_s": med[False][0], "full_cpu_s": med[False][1],
            "result_only_wall_s": med[True][0], "result_only_cpu_s": med[True][1],
            "wall_ratio_full_over_result_only": med[False][0] / med[True][0],
            "cpu_ratio_full_over_result_only": med[False][1] / med[True][1]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--procedures",
                    default="self-calibration,rotation-alignment,calibration-19pos")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-case-cost-") as d:
        figures = {p: measure(p, args.repeats, Path(d)) for p in args.procedures.split(",")}
    print(json.dumps({"benchmark": "campaign case: full run / result only",
                      "cpu_model": cpu_model(), "repeats": args.repeats,
                      "settings": SETS, "procedures": figures}, indent=1))


if __name__ == "__main__":
    main()

"""Wall time and outcome of `bench run compare --sim` (both 3.3 h legs), JSON medians.

Usage: python benchmarks/bench_compare.py [--repeats N] [extra bench run args, e.g.
--set sim.scenario=disturbed, --set procedure.compare.noise_floor=true]. Target <= 90 s
wall (two legs in parallel, one per core).
Prints one JSON object: median wall time, each repeat's exit code, and the last run's
largest velocity errors and improvement (the Show figures: paper scenario >= 90 %
north and east, disturbed >= 50 % north and >= 80 % east).

If this build's `bench run` does not dispatch to procedures.compare.run yet (see
"Requests to runner" in docs/contracts.md), it runs `python -m procedures.compare`,
which is the same code, and says so in "command".
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _once(args: list[str]) -> tuple[float, int, dict, str]:
    with tempfile.TemporaryDirectory() as out:
        cmd = [sys.executable, "-m", "bench", "run", "compare", "--sim", "-q", "--out", out,
               *args]
        t0 = time.perf_counter()
        p = subprocess.run(cmd, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        used = "bench run compare"
        if p.returncode == 2 and "does not dispatch" in p.stdout + p.stderr:
            cmd = [sys.executable, "-m", "procedures.compare", out, "--sim", *args]
            t0 = time.perf_counter()
            p = subprocess.run(cmd, capture_output=True, text=True)
            wall = time.perf_counter() - t0
            used = "python -m procedures.compare"
        try:
            res = json.loads((Path(out) / "result.json").read_text())
        except (OSError, ValueError):
            res = {"status": "no result", "reason": p.stderr.strip()[-300:]}
    return wall, p.returncode, res, used


def main() -> int:
    args = sys.argv[1:]
    repeats = 3
    if "--repeats" in args:
        i = args.index("--repeats")
        repeats = int(args[i + 1])
        del args[i:i + 2]
    walls, codes, res, used = [], [], {}, ""
    for _ in range(repeats):
        wall, code, res, used = _once(args)
        walls.append(wall)
        codes.append(code)
    legs = {leg: (res.get(leg) or {}).get("navigation", {}).get("max_abs_velocity_error_mps")
            for leg in ("self_calibration", "rotation_alignment", "noise_floor") if leg in res}
    print(json.dumps({"benchmark": "compare", "args": args, "command": used,
                      "repeats": repeats, "median_wall_s": statistics.median(walls),
                      "wall_s": walls, "exit_codes": codes, "target_s": 90.0,
                      "status": res.get("status"), "reason": res.get("reason"),
                      "max_abs_velocity_error_mps": legs,
                      "improvement": res.get("improvement"),
                      "improvement_at_noise_floor": res.get("improvement_at_noise_floor")}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Wall time and outcome of `bench run compare --sim` (both 3.3 h legs), JSON medians.

Usage: python benchmarks/bench_compare.py [--repeats N] [extra bench run args, e.g.
--set sim.scenario=disturbed, --set procedure.compare.noise_floor=true]. Target <= 90 s
wall (two legs in parallel, one per core).
Prints one JSON object: median wall time, each repeat's exit code, and the last run's
largest velocity errors and improvement (the Show figures: paper scenario >= 90 %
north and east, disturbed >= 50 % north and >= 80 % east).
"""

from __future__ import annotations

import json
import statistics
import sys

from bench.simulate import repeats_arg, timed_runs


def main() -> int:
    repeats, args = repeats_arg(sys.argv[1:])
    walls, codes, res = timed_runs("compare", args, repeats)
    legs = {leg: (res.get(leg) or {}).get("navigation", {}).get("max_abs_velocity_error_mps")
            for leg in ("self_calibration", "rotation_alignment", "noise_floor") if leg in res}
    print(json.dumps({"benchmark": "compare", "args": args, "command": "bench run compare",
                      "repeats": repeats, "median_wall_s": statistics.median(walls),
                      "wall_s": walls, "exit_codes": codes, "target_s": 90.0,
                      "status": res.get("status"), "reason": res.get("reason"),
                      "max_abs_velocity_error_mps": legs,
                      "improvement": res.get("improvement"),
                      "improvement_at_noise_floor": res.get("improvement_at_noise_floor")}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Processing time of the full chains (coarse, reverse, forward, fine) for their paths at
200 Hz on the simulated world's samples; prints JSON medians over repeats.

    python benchmarks/bench_chain.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import json
import time

from bench.simulate import process, resolved_cfg, run_path
from procedures import rotation_alignment as ra
from procedures import self_calibration as sc


def time_chain(module, cfg: dict, repeats: int) -> dict:
    path = module.build_path(cfg)
    batch, _, _ = run_path(cfg, path)
    process(module, batch, cfg)  # compile / load the numba cache first
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        process(module, batch, cfg)
        times.append(time.perf_counter() - t0)
    times.sort()
    return {"imu_s": path.duration_s, "samples": len(batch),
            "median_s": times[len(times) // 2], "min_s": times[0], "repeats": repeats}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    cfg = resolved_cfg("disturbed")
    print(json.dumps({"self-calibration": time_chain(sc, cfg, args.repeats),
                      "rotation-alignment": time_chain(ra, cfg, args.repeats),
                      "target_s": 3.0}, indent=1))


if __name__ == "__main__":
    main()

"""Monte Carlo of the self-calibration chain over seeds; prints JSON.

For each scenario and seed: simulate the 615 s path on the World (direct), run the chain,
compare with the World's truth (constant errors, plus the Gauss-Markov drift and bias at
the end of the calibration; the true C_r^n at the last sample). Per calibrated parameter
and attitude angle: the RMS error over seeds, the mean filter 1-sigma, and their ratio
(an honest filter: near 1). Seeds 1-200: every ratio within 0.90-1.09 (realistic) and
0.78-1.05 (disturbed; the low ones on the cautious side).

    python benchmarks/mc_self_calibration.py [--seeds 10] [--first-seed 1]
                                             [--scenarios realistic disturbed]
                                             [--path-file FILE]

The user feature is the campaign (docs/campaigns.md): ``bench campaign run
campaigns/selfcal-realistic.toml --out DIR`` runs the same cases through ``bench run`` on
Dask, and ``bench campaign report DIR`` gives the same table (result.json's truth of the
drift and the accelerometer bias is, as here, the constant plus the Gauss-Markov state at
the end of the calibration).
"""

from __future__ import annotations

import argparse
import json

from bench.simulate import mc_table
from procedures import self_calibration as sc


def summarise(scenario: str, seeds: list[int], path_file: str = "") -> dict:
    over = {"procedure": {"self-calibration": {"path_file": path_file}}} if path_file else {}
    table = mc_table(sc, scenario, seeds, **over)
    ratios = [v["rms_over_sigma"] for v in table.values()]
    return {"seeds": seeds, "parameters": table, "ratio_range": [min(ratios), max(ratios)]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--first-seed", type=int, default=1)
    ap.add_argument("--scenarios", nargs="+", default=["realistic", "disturbed"])
    ap.add_argument("--path-file", default="", help="run this path file (docs/path-files.md)")
    args = ap.parse_args()
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    print(json.dumps({s: summarise(s, seeds, args.path_file) for s in args.scenarios},
                     indent=1))


if __name__ == "__main__":
    main()

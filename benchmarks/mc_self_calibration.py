"""Monte Carlo of the self-calibration chain over seeds; prints JSON.

For each scenario and seed: simulate the 615 s path on the World (direct), run the chain,
compare with the World's truth. Per calibrated parameter and attitude angle: the RMS
error over seeds, the mean filter 1-sigma, and their ratio (an honest filter: 0.5-2).

    python benchmarks/mc_self_calibration.py [--seeds 10] [--scenarios realistic disturbed]
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "tests"))
from chain_sim import resolved_cfg, run_path  # noqa: E402

from bench.nav.attitude import euler_difference_arcsec  # noqa: E402
from procedures import self_calibration as sc  # noqa: E402

GROUPS = ("accel_bias_ug", "gyro_scale_factor_ppm", "gyro_misalignment_arcsec",
          "gyro_drift_deg_h", "accel_scale_factor_ppm", "accel_misalignment_arcsec")


def one_run(scenario: str, seed: int) -> tuple[dict, dict, np.ndarray, np.ndarray]:
    cfg = resolved_cfg(scenario, sim={"seed": seed})
    batch, world, c_rn = run_path(cfg, sc.build_path(cfg))
    chain = sc.make_chain(cfg)
    chain.feed(batch)
    res = chain.result()
    att_err = euler_difference_arcsec(chain.c_rn(), c_rn[-1])
    sig = np.array([res["alignment"]["sigma"][k]
                    for k in ("heading_arcsec", "pitch_arcsec", "roll_arcsec")])
    return res, world.settings.errors.to_dict(), att_err, sig


def summarise(scenario: str, seeds: list[int]) -> dict:
    errs: dict[str, list[float]] = {}
    sigs: dict[str, list[float]] = {}
    for seed in seeds:
        res, truth, att_err, att_sig = one_run(scenario, seed)
        cal = res["calibration"]
        for g in GROUPS:
            for k, v in cal[g].items():
                errs.setdefault(f"{g}.{k}", []).append(v - truth[g][k])
                sigs.setdefault(f"{g}.{k}", []).append(cal["sigma"][g][k])
        for i, k in enumerate(("heading_arcsec", "pitch_arcsec", "roll_arcsec")):
            errs.setdefault(f"alignment.{k}", []).append(float(att_err[i]))
            sigs.setdefault(f"alignment.{k}", []).append(float(att_sig[i]))
    out = {}
    for key in errs:
        rms = float(np.sqrt(np.mean(np.square(errs[key]))))
        sigma = float(np.mean(sigs[key]))
        out[key] = {"rms_error": rms, "mean_sigma": sigma, "rms_over_sigma": rms / sigma,
                    "mean_error": float(np.mean(errs[key]))}
    cal_ratios = [v["rms_over_sigma"] for k, v in out.items()
                  if k.split(".")[0] in GROUPS[:3]]
    return {"seeds": len(seeds), "parameters": out,
            "calibrated_ratio_range": [min(cal_ratios), max(cal_ratios)]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--scenarios", nargs="+", default=["realistic", "disturbed"])
    args = ap.parse_args()
    seeds = list(range(1, args.seeds + 1))
    print(json.dumps({s: summarise(s, seeds) for s in args.scenarios}, indent=1))


if __name__ == "__main__":
    main()

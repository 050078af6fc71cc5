"""What limits the heading of self-calibration: covariance over the whole path (JSON).

    python benchmarks/heading_bound.py [PATH_FILE] [--scenario realistic]

For the path (default: the built-in 615 s one) it prints the predicted end-of-path
heading 1-sigma of:
- ``chain``: the chain as it runs (calibration filter, then the fine alignment with the
  calibrated terms as consider states);
- ``all_data_all_states``: one filter estimating all 27 states over the whole path
  (what a fixed-interval smoother or further passes over the stored record could reach
  at the end: the smoother's estimate at the last sample is the filter's);
- the same with the gyro bias instability off, the angle random walk off, the
  accelerometer bias instability off, and with the angle random walk alone;
- ``gyrocompass_arw_only``: the textbook static gyrocompass over the whole path,
  sigma = N / (w_ie cos(lat) sqrt(T)), for comparison.
"""

from __future__ import annotations

import argparse
import json
import math

from bench import pathfile
from bench.nav.earth import EARTH_RATE_RAD_S
from bench.path import Path
from bench.settings import load_config
from procedures import self_calibration
from procedures.path_bound import predict


def _whole(path: Path) -> Path:
    phases = [(a, b, n) for a, b, n in path.phases if n not in ("calibration",
                                                                 "fine-alignment")]
    return Path(path.name, path.duration_s, path.steps,
                phases + [(0.0, path.duration_s, "calibration")])


def _noise(scenario: str, **over: float) -> dict:
    """The scenario's config with some sim noise terms set; loaded through the settings
    (not edited afterwards) so the filter's AUTO noise model follows them."""
    return load_config(sim=True, sets=[f"sim.scenario={scenario}"]
                       + [f"sim.noise.{k}={v}" for k, v in over.items()])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("path_file", nargs="?", default=None)
    ap.add_argument("--scenario", default="realistic")
    args = ap.parse_args()
    cfg = load_config(sim=True, sets=[f"sim.scenario={args.scenario}"])
    path = pathfile.load(args.path_file).path if args.path_file \
        else self_calibration.build_path(cfg)
    whole = _whole(path)
    noise = cfg["sim"]["noise"]
    lat = math.radians(float(cfg["site"]["latitude_deg"]))
    arw_rad_rt_s = float(noise["gyro_arw_deg_rt_h"]) * math.pi / 180.0 / 60.0
    gyrocompass = arw_rad_rt_s / (EARTH_RATE_RAD_S * math.cos(lat)
                                  * math.sqrt(path.duration_s)) * 180.0 / math.pi * 3600.0

    def heading(p: Path, c: dict) -> float:
        return round(predict(p, c)["attitude"]["heading_arcsec"], 2)

    out = {
        "path": path.name, "duration_s": path.duration_s, "scenario": args.scenario,
        "chain_heading_sigma_arcsec": heading(path, cfg),
        "all_data_all_states_heading_sigma_arcsec": heading(whole, cfg),
        "all_data_no_gyro_bias_instability_arcsec": heading(
            whole, _noise(args.scenario, gyro_bias_instability_deg_h=0.0)),
        "all_data_no_angle_random_walk_arcsec": heading(
            whole, _noise(args.scenario, gyro_arw_deg_rt_h=0.0)),
        "all_data_no_accel_bias_instability_arcsec": heading(
            whole, _noise(args.scenario, accel_bias_instability_ug=0.0)),
        "all_data_arw_only_arcsec": heading(
            whole, _noise(args.scenario, accel_bias_instability_ug=0.0,
                          gyro_bias_instability_deg_h=0.0, accel_white_ug_rt_hz=0.0)),
        "gyrocompass_arw_only_arcsec": round(gyrocompass, 2),
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()

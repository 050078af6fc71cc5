"""Summaries of benchmarks/mc_calibration_19pos.py rows: RMS/sigma tables and Table 7.

    python benchmarks/mc_calibration_19pos_summary.py rms REF.jsonl [--model gauss-markov]
    python benchmarks/mc_calibration_19pos_summary.py table7 REF.jsonl SC.jsonl

``rms``: per term, the RMS over seeds of the error against the constant truth (and
against constant + the bias-instability state at the estimate's time), over the mean
printed 1-sigma. ``table7``: reference seed i paired with self-calibration seed
i + 1000 (independent runs of the same sensor): the fraction of pairs within the Table 7
bounds (8 ug, 3 ppm, 5"), the RMS of the difference over its expected 1-sigma, and the
bound on the accelerometer-bias fraction that the bias instability alone sets.
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

BOUNDS = {"accel_bias_ug": 8.0, "gyro_scale_factor_ppm": 3.0,
          "gyro_misalignment_arcsec": 5.0}
INSTABILITY = {"accel_bias_ug": 5.0, "gyro_drift_deg_h": 0.003}   # realistic data sheet
TAU_S = 300.0


def load(path: str) -> list[dict]:
    with open(path) as f:
        return [json.loads(line) for line in f if line.strip()]


def rms_table(rows: list[dict], model: str) -> dict:
    out = {}
    for term in rows[0][model]:
        v = [r[model][term] for r in rows]
        e_c = np.array([x["estimate"] - x["constant"] for x in v])
        e_n = e_c - np.array([x["instability"] for x in v])
        sig = float(np.mean([x["sigma"] for x in v]))
        out[term] = {"rms_over_sigma_constant": float(np.sqrt(np.mean(e_c ** 2)) / sig),
                     "rms_over_sigma_now": float(np.sqrt(np.mean(e_n ** 2)) / sig),
                     "rms_error_constant": float(np.sqrt(np.mean(e_c ** 2))),
                     "mean_sigma": sig, "mean_error": float(np.mean(e_c))}
    return out


def lower_bound_sigma(duration_s: float, sigma: float, tau_s: float = TAU_S) -> float:
    """Smallest 1-sigma of any estimate of a constant c from y(t) = c + b(t) seen without
    noise over duration_s, b a stationary first-order Gauss-Markov process (sigma, tau):
    Fisher information (1 + T / (2 tau)) / sigma^2."""
    return sigma / math.sqrt(1.0 + duration_s / (2.0 * tau_s))


def table7(ref: list[dict], sc: list[dict], model: str = "gauss-markov") -> dict:
    by_seed = {r["seed"]: r for r in sc}
    pairs = [(r, by_seed[r["seed"] + 1000]) for r in ref if r["seed"] + 1000 in by_seed]
    if not pairs:
        return {"pairs": 0}
    out: dict = {"pairs": len(pairs), "terms": {}}
    all_ok = np.ones(len(pairs), bool)
    group_ok = {g: np.ones(len(pairs), bool) for g in BOUNDS}
    for term in pairs[0][0][model]:
        group = term.split(".")[0]
        if group not in BOUNDS:
            continue
        d, s = [], []
        for a, b in pairs:
            x, y = a[model][term], b["self-calibration"][term]
            d.append(y["estimate"] - x["estimate"])
            s.append(math.sqrt(x["sigma"] ** 2 + y["sigma"] ** 2
                               + INSTABILITY.get(group, 0.0) ** 2))
        d, s = np.array(d), np.array(s)
        ok = np.abs(d) <= BOUNDS[group]
        all_ok &= ok
        group_ok[group] &= ok
        out["terms"][term] = {"within_bound": float(np.mean(ok)),
                              "rms_difference": float(np.sqrt(np.mean(d ** 2))),
                              "mean_expected_sigma": float(np.mean(s)),
                              "rms_over_expected_sigma": float(np.sqrt(np.mean((d / s) ** 2))),
                              "predicted_within_bound": float(np.mean(
                                  [math.erf(BOUNDS[group] / (si * math.sqrt(2))) for si in s]))}
    out["groups_within_bound"] = {g: float(np.mean(v)) for g, v in group_ok.items()}
    out["all_within_bounds"] = float(np.mean(all_ok))
    t_ref = pairs[0][0]["time_s"] - 11.0   # data from the end of the set-up + 5 s
    t_sc = pairs[0][1]["time_s"]
    lb = math.hypot(lower_bound_sigma(t_ref, 5.0), lower_bound_sigma(t_sc, 5.0))
    p = math.erf(BOUNDS["accel_bias_ug"] / (lb * math.sqrt(2)))
    out["bias_bound"] = {"reference_data_s": t_ref, "self_calibration_data_s": t_sc,
                         "difference_sigma_lower_bound_ug": lb,
                         "max_fraction_within_8ug_per_axis": p,
                         "max_fraction_within_8ug_all_axes": p ** 3}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("what", choices=("rms", "table7"))
    ap.add_argument("files", nargs="+")
    ap.add_argument("--model", default="gauss-markov")
    args = ap.parse_args()
    if args.what == "rms":
        rows = load(args.files[0])
        res = {"seeds": len(rows), "table": rms_table(rows, args.model)}
        vals = [v["rms_over_sigma_constant"] for v in res["table"].values()]
        res["range_constant"] = [min(vals), max(vals)]
    else:
        res = table7(load(args.files[0]), load(args.files[1]), args.model)
    print(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()

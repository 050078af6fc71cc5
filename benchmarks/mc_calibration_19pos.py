"""Monte Carlo of the 19-position reference and of self-calibration; rows as JSON lines.

Each seed simulates one run on the World (direct transport, in-process) and writes one
JSON line: every calibrated term's estimate, printed 1-sigma, the constant truth and
the World's Gauss-Markov bias-instability state at the time the estimate refers to
(the end of the 19-position part, or self-calibration's switch to fine alignment).

    python benchmarks/mc_calibration_19pos.py ref realistic 1 100 OUT.jsonl
    python benchmarks/mc_calibration_19pos.py sc realistic 1001 100 OUT.jsonl
    python benchmarks/mc_calibration_19pos.py ref sensor2 1 100 OUT.jsonl --models \
        gauss-markov random-walk
    python benchmarks/mc_calibration_19pos.py ref realistic 1 100 OUT.jsonl \
        --set zero_velocity_sigma_mps=1e-5

``sensor2`` is ``realistic`` with campaigns/calibration_19pos_sensor2_config.toml over
it; ``nobi:<scenario>`` switches the simulated bias instability off. ``ref`` runs the
reference filter with each ``--models`` entry on the same samples (``random-walk`` is
the instability as a random walk on the constants, the former model). Summaries:
benchmarks/mc_calibration_19pos_summary.py.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import time

from bench.simulate import resolved_cfg, run_path
from procedures import calibration_19pos as c19
from procedures import self_calibration as sc

ROOT = pathlib.Path(__file__).resolve().parents[1]

try:
    import tomllib
except ImportError:  # Python 3.10
    import tomli as tomllib

SENSOR2 = ROOT / "campaigns" / "calibration_19pos_sensor2_config.toml"
GROUPS = ("accel_bias_ug", "gyro_drift_deg_h", "gyro_scale_factor_ppm",
          "gyro_misalignment_arcsec", "accel_scale_factor_ppm", "accel_misalignment_arcsec")


def config(name: str, seed: int, procedure: dict | None = None) -> dict:
    """The resolved config of a named case at a seed (every override goes through the
    loader: the settings of a resolved config are fixed)."""
    nobi = name.startswith("nobi:")
    scenario = name.split(":", 1)[1] if nobi else name
    sim: dict = {"seed": int(seed)}
    over: dict = {"procedure": procedure or {}}
    if scenario == "sensor2":
        with open(SENSOR2, "rb") as f:
            extra = tomllib.load(f)
        scenario = extra["sim"].get("scenario", "realistic")
        over["site"] = extra["site"]
        sim.update(attitude=extra["sim"]["attitude"], imu_errors=extra["sim"]["imu_errors"])
    if nobi:
        sim["noise"] = {"accel_bias_instability_ug": 0.0, "gyro_bias_instability_deg_h": 0.0}
    return resolved_cfg(scenario, sim=sim, **over)


def _terms(cal: dict, truth: dict, gm: tuple) -> dict:
    drift_gm, bias_gm = gm
    out = {}
    for g in GROUPS:
        for i, k in enumerate(cal[g]):
            inst = {"accel_bias_ug": bias_gm, "gyro_drift_deg_h": drift_gm}.get(g)
            out[f"{g}.{k}"] = {"estimate": cal[g][k], "sigma": cal["sigma"][g][k],
                               "constant": truth[g][k],
                               "instability": float(inst[i]) if inst is not None else 0.0}
    return out


def run_ref(name: str, seed: int, models: list[str], over: dict | None = None) -> dict:
    cfg = config(name, seed, {c19.NAME: {"compare_with": "none", **(over or {})}})
    path = c19.build_path(cfg)
    t_end = path.phases[1][1]
    batch, world, _ = run_path(cfg, path, snap_s=(t_end,))
    truth = world.settings.errors.to_dict()
    row: dict = {"seed": seed, "case": name, "kind": "ref", "time_s": t_end}
    for model in models:
        chain = c19.Chain(cfg)
        f = chain.filter
        chain.filter = c19.Filter19(cfg, chain.path, f.t0_s, f.cal_end_s, f.rate_hz,
                                    model=model)
        chain.feed(batch)
        row[model] = _terms(chain.result()["calibration"], truth,
                            world.bias_snapshots[t_end])
    return row


def run_sc(name: str, seed: int) -> dict:
    cfg = config(name, seed)
    path = sc.build_path(cfg)
    switch = next(end for _, end, ph in path.phases if ph == "calibration")
    batch, world, _ = run_path(cfg, path, snap_s=(switch,))
    chain = sc.make_chain(cfg)
    chain.feed(batch)
    truth = world.settings.errors.to_dict()
    return {"seed": seed, "case": name, "kind": "sc", "time_s": switch,
            "self-calibration": _terms(chain.result()["calibration"], truth,
                                       world.bias_snapshots[switch])}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("kind", choices=("ref", "sc"))
    ap.add_argument("case")
    ap.add_argument("first_seed", type=int)
    ap.add_argument("seeds", type=int)
    ap.add_argument("out")
    ap.add_argument("--models", nargs="+", default=["gauss-markov"])
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                    help="[procedure.calibration-19pos] keys of the reference (numbers)")
    args = ap.parse_args()
    over = {k: float(v) for k, v in (kv.split("=", 1) for kv in args.set)}
    done = set()
    out = pathlib.Path(args.out)
    if out.exists():  # resume
        done = {json.loads(line)["seed"] for line in out.read_text().splitlines() if line}
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        if seed in done:
            continue
        t = time.process_time()
        row = run_ref(args.case, seed, args.models, over) if args.kind == "ref" \
            else run_sc(args.case, seed)
        row["cpu_s"] = time.process_time() - t
        with out.open("a") as f:
            f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()

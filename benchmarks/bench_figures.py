"""The report's figures as a run draws them: once each, in a fresh process; prints one
JSON object.

A nav-trial's report.md has the calibration chain's convergence figure (12 estimates
with their 3-sigma bands, on the filter's time axis) and the rotation path's figure;
a ``compare`` adds the velocity errors of two alignments. Each of ``--repeats`` child
processes imports ``bench.plots`` (matplotlib) and draws each figure once, from
histories of those shapes (random walks: what is drawn, not its values, sets the cost);
printed: medians of the CPU seconds of the import and of each first draw, which loads
fonts and the renderer as a run's does.

    python benchmarks/bench_figures.py [--repeats 5]

Run it in two trees, one after the other, to compare them on one machine.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path as FsPath

import numpy as np
from _common import cpu_model

ESTIMATES = [("accel bias", "ug", "xyz"), ("gyro SF", "ppm", "xyz"),
             ("gyro mis", "arcsec", ("xy", "xz", "yx", "yz", "zx", "zy"))]
FILTER_ROWS = 277  # rows of a self-calibration's estimate history (one per filter step)
NAV_ROWS = 3387  # rows of a nav-trial's navigation history


def convergence(rng: np.random.Generator) -> dict:
    t = np.linspace(0.0, 920.0, FILTER_ROWS)
    est, sig, truth, units = {}, {}, {}, {}
    for label, unit, names in ESTIMATES:
        for n in names:
            key = f"{label} {n}"
            est[key] = np.cumsum(rng.normal(0.0, 1.0, t.size))
            sig[key] = 300.0 * np.exp(-t / 200.0) + 1.0
            truth[key], units[key] = float(est[key][-1]), unit
    return {"calibration": {"time_s": t, "estimates": est, "sigma": sig, "truth": truth,
                            "units": units, "xlabel": "filter time, s"}}


def navigation(rng: np.random.Generator) -> dict:
    t = np.linspace(0.0, 11880.0, NAV_ROWS)
    return {label: {"time_s": t, "pos_err_m": np.abs(np.cumsum(rng.normal(0, 1, t.size))),
                    "vel_err_n_mps": np.cumsum(rng.normal(0, 1e-3, (t.size, 3)), axis=0)}
            for label in ("self_calibration", "rotation_alignment")}


def cpu_s(fn) -> float:
    """The CPU seconds of ``fn()``."""
    c0 = time.process_time()
    fn()
    return time.process_time() - c0


def once() -> dict:
    """One process's import and first draws: CPU seconds each."""
    c0 = time.process_time()
    from bench import plots  # matplotlib with it

    out = {"import": time.process_time() - c0}
    from bench.settings import load_config
    from procedures import nav_trial

    path = nav_trial.build_path(load_config(None))
    rng = np.random.default_rng(1)
    conv, navs = convergence(rng), navigation(rng)
    with tempfile.TemporaryDirectory() as tmp:
        d = FsPath(tmp)
        out["convergence"] = cpu_s(lambda: plots.plot_convergence(
            d / "c.png", "calibration", conv["calibration"]))
        out["rotation_path"] = cpu_s(lambda: plots.plot_path(d / "p.png", path))
        out["velocity_errors"] = cpu_s(lambda: plots.plot_velocity_errors(d / "v.png", navs))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--once", action="store_true", help="(the child's part)")
    args = ap.parse_args()
    if args.once:
        print(json.dumps(once()))
        return
    rows = [json.loads(subprocess.run([sys.executable, __file__, "--once"], check=True,
                                      capture_output=True, text=True).stdout)
            for _ in range(args.repeats)]
    cpu_s = {k: statistics.median(r[k] for r in rows) for k in rows[0]}
    print(json.dumps({
        "benchmark": "report figures, first draws", "cpu_model": cpu_model(),
        "repeats": args.repeats, "cpu_s": cpu_s,
        "nav_trial_figures_cpu_s": cpu_s["convergence"] + cpu_s["rotation_path"],
        "all_figures_cpu_s": sum(v for k, v in cpu_s.items() if k != "import"),
        "all": rows}, indent=1))


if __name__ == "__main__":
    main()

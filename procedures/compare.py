"""compare: the same simulated sensor aligned both ways, each followed by the same trial.

Two nav-trial runs with identical settings and seed (so the same World, sensor errors
and noise), one with ``alignment = "self-calibration"`` and one with
``"rotation-alignment"``, run as two processes in parallel (2 cores). The merged
result.json is ``{"self_calibration": {...}, "rotation_alignment": {...},
"improvement": {"north": .., "east": ..}}``, the improvement being the fractional
reduction of the largest north/east velocity error: 1 - self / rotation.

Use: ``python -m procedures.compare OUT_DIR [bench run options...]`` (the options are
passed to both ``bench run nav-trial`` legs, e.g. ``--sim --set nav.duration_s=3600``).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path as FsPath

import numpy as np

NAME = "compare"
DESCRIPTION = "self-calibration vs rotation-only alignment, same sensor, same nav trial"
LEGS = ("self_calibration", "rotation_alignment")


def improvement(self_cal: dict, rotation: dict) -> dict:
    """1 - |self| / |rotation| of the largest north and east velocity errors."""
    a = self_cal["navigation"]["max_abs_velocity_error_mps"]
    b = rotation["navigation"]["max_abs_velocity_error_mps"]
    return {k: float(1.0 - a[k] / b[k]) if b[k] > 0 else None for k in ("north", "east")}


def run_compare(out_dir: str | FsPath, bench_args: list[str]) -> dict:
    """Run both legs in parallel, merge, write result.json and report.md; return it."""
    out = FsPath(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    procs = {}
    for leg in LEGS:
        cmd = [sys.executable, "-m", "bench", "run", "nav-trial", *bench_args,
               "--set", f"procedure.nav-trial.alignment={leg.replace('_', '-')}",
               "--out", str(out / leg)]
        procs[leg] = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                      text=True)
    results = {}
    for leg, p in procs.items():
        _, err = p.communicate()
        f = out / leg / "result.json"
        if not f.exists():
            raise RuntimeError(f"compare: leg {leg} wrote no result ({err.strip()[-300:]})")
        results[leg] = json.loads(f.read_text())
    status = "completed" if all(r.get("status") == "completed" for r in results.values()) \
        else "failed"
    merged = {"procedure": NAME, "status": status, **results}
    if status == "completed":
        merged["improvement"] = improvement(results["self_calibration"],
                                            results["rotation_alignment"])
    (out / "result.json").write_text(json.dumps(merged, indent=2))
    from bench.report import write_report

    hist = {}
    for leg, r in results.items():
        h = (r.get("navigation") or {}).get("velocity_error_history")
        if h:
            v = np.zeros((len(h["time_s"]), 3))
            v[:, 0], v[:, 2] = h["north_mps"], h["east_mps"]
            hist[leg] = {"time_s": np.asarray(h["time_s"]), "vel_err_n_mps": v}
    write_report(out, merged, hist)
    return merged


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv:
        print("usage: python -m procedures.compare OUT_DIR [bench run options]",
              file=sys.stderr)
        return 2
    res = run_compare(argv[0], argv[1:])
    print(json.dumps({"status": res["status"], "improvement": res.get("improvement")}))
    return 0 if res["status"] == "completed" else 1


if __name__ == "__main__":
    raise SystemExit(main())

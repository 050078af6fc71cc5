"""Start-up time of the light commands against importing numpy alone.

Prints JSON: the median wall time of ``bench procedures``, ``bench --help`` and
``python -c "import numpy"`` over ``--repeats`` runs each (interleaved, so a change of
load hits all alike), the ratios to the numpy import (the target for ``bench
procedures`` is at most 2), whether numba or scipy was imported, and the CPU model.

    python benchmarks/bench_startup.py [--repeats 7]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time

from _common import cpu_model

HEAVY = ("numba", "scipy")
COMMANDS = {
    "bench procedures": [sys.executable, "-m", "bench", "procedures"],
    "bench --help": [sys.executable, "-m", "bench", "--help"],
    "import numpy": [sys.executable, "-c", "import numpy"],
}


def wall_s(cmd: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
    return time.perf_counter() - t0


def heavy_imports(cmd: list[str]) -> list[str]:
    """The heavy packages a command imports (from ``-X importtime``)."""
    err = subprocess.run([cmd[0], "-X", "importtime", *cmd[1:]], capture_output=True,
                         text=True).stderr
    names = {line.rsplit("|", 1)[-1].strip() for line in err.splitlines() if "|" in line}
    return sorted(h for h in HEAVY if h in names)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    for cmd in COMMANDS.values():  # warm the file cache and the bytecode
        wall_s(cmd)
    times: dict[str, list[float]] = {name: [] for name in COMMANDS}
    for _ in range(args.repeats):
        for name, cmd in COMMANDS.items():
            times[name].append(wall_s(cmd))
    med = {name: statistics.median(ts) for name, ts in times.items()}
    numpy_s = med["import numpy"]
    print(json.dumps({
        "cpu": cpu_model(),
        "repeats": args.repeats,
        "median_s": {k: round(v, 4) for k, v in med.items()},
        "ratio_to_import_numpy": {k: round(v / numpy_s, 2) for k, v in med.items()
                                  if k != "import numpy"},
        "target_bench_procedures_ratio": 2.0,
        "heavy_imports": {k: heavy_imports(cmd) for k, cmd in COMMANDS.items()
                          if k != "import numpy"},
    }, indent=2))


if __name__ == "__main__":
    main()

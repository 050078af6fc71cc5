"""cProfile of one ``bench`` command in this process (``python -m cProfile -m bench``
writes nothing: ``bench`` ends with ``os._exit``); prints the wall and CPU seconds and
writes the stats for ``pstats``.

    python benchmarks/profile_run.py OUT.prof run nav-trial --sim --quiet --out DIR
"""

from __future__ import annotations

import cProfile
import json
import sys
import time

from bench.cli import main as bench_main


def main() -> None:
    out, args = sys.argv[1], sys.argv[2:]
    profile = cProfile.Profile()
    t0, c0 = time.perf_counter(), time.process_time()
    profile.enable()
    code = bench_main(args)
    profile.disable()
    profile.dump_stats(out)
    print(json.dumps({"exit": code, "wall_s": time.perf_counter() - t0,
                      "cpu_s": time.process_time() - c0, "stats": out}))


if __name__ == "__main__":
    main()

"""CPU of a bench command as the test suite starts it: in a new interpreter, against
forked from the suite's pre-imported server (tests/_forked.py).

Prints JSON: per command, the median CPU seconds (user + system of the command and the
processes it reaped, from ``wait4``) over ``--repeats`` runs each way, interleaved so a
change of load hits both alike, their ratio, the server's start-up CPU (paid once per
pytest worker and import-time environment), and the CPU model.

    python benchmarks/bench_forked_commands.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path as FsPath

from _common import cpu_model

ROOT = FsPath(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
import _forked  # noqa: E402

COMMANDS = {
    "spin-check (wire)": ["run", "spin-check", "--sim", "-q", "--out", "{out}"],
    "table --help": ["table", "--help"],
    "replay of a spin-check": ["replay", "{run}", "--out", "{out}"],
}


def _fresh_cpu_s(cmd: list[str]) -> float:
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _, status, usage = os.wait4(p.pid, 0)
    p.returncode = os.waitstatus_to_exitcode(status)
    assert p.returncode == 0, cmd
    return usage.ru_utime + usage.ru_stime


def _forked_cpu_s(cmd: list[str]) -> float:
    p = _forked.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    assert p.wait() == 0 and p.cpu_s is not None, cmd
    return p.cpu_s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    server = _forked._server(dict(os.environ))
    server.close()  # reaped: its start-up CPU is now in RUSAGE_CHILDREN
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    start_cpu_s = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    _forked._SERVERS.clear()
    with tempfile.TemporaryDirectory() as tmp:
        recorded = FsPath(tmp) / "recorded"
        _fresh_cpu_s(_forked.BENCH + ["run", "spin-check", "--sim", "-q", "--out",
                                      str(recorded)])
        rows: dict[str, dict] = {}
        for name, template in COMMANDS.items():
            runs: dict[str, list[float]] = {"fresh": [], "forked": []}
            for i in range(args.repeats):
                for way, measure in (("fresh", _fresh_cpu_s), ("forked", _forked_cpu_s)):
                    out = FsPath(tmp) / f"{len(rows)}-{way}-{i}"
                    cmd = _forked.BENCH + [a.format(out=out, run=recorded) for a in template]
                    runs[way].append(measure(cmd))
            fresh, forked = (statistics.median(runs[w]) for w in ("fresh", "forked"))
            rows[name] = {"fresh_cpu_s": round(fresh, 3), "forked_cpu_s": round(forked, 3),
                          "forked_over_fresh": round(forked / fresh, 3)}
    print(json.dumps({"cpu": cpu_model(), "repeats": args.repeats,
                      "server_start_cpu_s": round(start_cpu_s, 3), "commands": rows},
                     indent=2))


if __name__ == "__main__":
    main()

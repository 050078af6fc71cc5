"""CPU of each thread of one command and of its child processes (Linux /proc), as JSON.

Polls /proc/PID/task/*/stat and schedstat of the command and its descendants until it
exits, keeping each thread's last figures: CPU seconds (user + system; the system part
also on its own, as ``sys_s``), seconds
runnable but waiting for a core (the run queue), and the rest of its life asleep
(blocked on I/O, a lock, a timer). Threads under 0.05 s of CPU are left out.

    python benchmarks/thread_cpu.py python -m bench run nav-trial --sim --quiet
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

from _common import cpu_model

TICK_S = 1.0 / os.sysconf("SC_CLK_TCK")


def _threads(pid: int, seen: dict[tuple[int, int], dict]) -> None:
    """Record every thread of ``pid`` and of its descendants."""
    task = Path(f"/proc/{pid}/task")
    try:
        tids = [int(t) for t in os.listdir(task)]
    except OSError:
        return
    for tid in tids:
        try:
            stat = (task / str(tid) / "stat").read_text()
            run_ns, wait_ns, _ = (task / str(tid) / "schedstat").read_text().split()
        except (OSError, ValueError):
            continue
        name = stat[stat.index("(") + 1:stat.rindex(")")]
        fields = stat[stat.rindex(")") + 2:].split()
        key = (pid, tid)
        row = seen.setdefault(key, {"pid": pid, "tid": tid, "first_seen": time.monotonic()})
        row.update(name=name, cpu_s=(int(fields[11]) + int(fields[12])) * TICK_S,
                   sys_s=int(fields[12]) * TICK_S,
                   run_queue_s=int(wait_ns) / 1e9, last_seen=time.monotonic())
    try:
        children = (task / str(pid) / "children").read_text().split()
    except OSError:
        children = []
    for child in children:
        _threads(int(child), seen)


def main(argv: list[str]) -> int:
    if not argv:
        print(__doc__, file=sys.stderr)
        return 2
    load = os.getloadavg()
    t0 = time.monotonic()
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL)
    seen: dict[tuple[int, int], dict] = {}
    while proc.poll() is None:
        _threads(proc.pid, seen)
        time.sleep(0.1)
    wall = time.monotonic() - t0
    rows = []
    for row in seen.values():
        if row["cpu_s"] < 0.05:
            continue
        life = row["last_seen"] - row["first_seen"]
        rows.append({"pid": row["pid"], "tid": row["tid"], "name": row["name"],
                     "cpu_s": round(row["cpu_s"], 2), "sys_s": round(row["sys_s"], 2),
                     "run_queue_s": round(row["run_queue_s"], 2),
                     "asleep_s": round(max(life - row["cpu_s"] - row["run_queue_s"], 0.0), 2)})
    per_process: dict[str, float] = {}
    for row in rows:
        per_process[str(row["pid"])] = round(per_process.get(str(row["pid"]), 0.0)
                                             + row["cpu_s"], 2)
    print(json.dumps({"command": argv, "cpu_model": cpu_model(), "exit_code": proc.returncode,
                      "wall_s": round(wall, 2), "load_average": load,
                      "load_average_end": os.getloadavg(), "per_process_cpu_s": per_process,
                      "threads": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

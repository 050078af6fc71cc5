"""How fast a table stops by itself once its host is gone (the host watchdog); prints one
JSON object (medians of --repeats).

For each protocol and way of dying, a host in another process sets the inner axis
turning at 20 deg/s on a simulated table served at real time (``bench sim serve
table``), waits until it turns at that rate, and then:
- ``killed``: gets SIGKILL (its kernel closes its socket or its CAN bus end);
- ``hung`` (scpi-table): stops its keepalive but keeps its socket open, as a host that
  froze or lost its cable.
An observer polls the table every 20 ms and notes when the fault is first latched and
when the axis is at rest, from the moment of the death. Expected: the fault within the
watchdog time (at once for a closed socket), then the ramp to rest at the acceleration
limit (20 deg/s at 30 deg/s^2: 0.67 s).

    python benchmarks/bench_watchdog.py [--repeats 3] [--watchdog-s 1]
"""

from __future__ import annotations

import argparse
import json
import os
import select
import signal
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path

from _common import cpu_model

from drivers.table.base import HOST_LOST_FAULT, Axis
from drivers.table.cia402 import Cia402Table
from drivers.table.scpi import ScpiTable

ROOT = Path(__file__).resolve().parent.parent
BENCH = [sys.executable, "-m", "bench"]
_HOST = """
import sys, time
from drivers.table.base import Axis
from drivers.table.cia402 import Cia402Table
from drivers.table.scpi import ScpiTable
url, watchdog_s, how = sys.argv[1], float(sys.argv[2]), sys.argv[3]
table = (ScpiTable if url.startswith("socket://") else Cia402Table)(url, watchdog_s=watchdog_s)
table.open()
table.enable(Axis.INNER)
table.set_rate(Axis.INNER, 20.0)
time.sleep(1.0)  # at full rate (0.67 s of ramp), kept on by the watchdog's keepalive
if how == "hung":
    table._keepalive.stop(5.0)
print("turning", flush=True)
time.sleep(120)
"""


def _env() -> dict[str, str]:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("", 0))
        port = s.getsockname()[1]
    env = dict(os.environ, CAN_CONFIG=json.dumps({"port": port}), PYTHONWARNINGS="ignore")
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH")) if p)
    return env


def _line(proc: subprocess.Popen, timeout_s: float = 30.0) -> str:
    ready, _, _ = select.select([proc.stdout], [], [], timeout_s)
    if not ready:
        raise SystemExit("no line from a child process")
    return proc.stdout.readline().strip()


def one(protocol: str, how: str, watchdog_s: float, env: dict[str, str]) -> dict:
    where = (["--can", "can://udp_multicast/239.74.163.40"] if protocol == "cia402"
             else ["--tcp", "127.0.0.1:0"])
    server = subprocess.Popen(BENCH + ["sim", "serve", "table", *where], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        url = _line(server)
        host = subprocess.Popen([sys.executable, "-c", _HOST, url, str(watchdog_s), how],
                                env=env, stdout=subprocess.PIPE, text=True)
        kind = ScpiTable if url.startswith("socket://") else Cia402Table
        with kind(url) as observer:
            if _line(host) != "turning":
                raise SystemExit("the host did not start turning")
            if how == "killed":
                host.send_signal(signal.SIGKILL)
            t0 = time.monotonic()
            fault_s = rest_s = None
            while rest_s is None and time.monotonic() - t0 < 20.0:
                st = observer.status(Axis.INNER)
                now = time.monotonic() - t0
                if st.fault_code == HOST_LOST_FAULT and fault_s is None:
                    fault_s = now
                if fault_s is not None and st.rate_deg_s == 0.0:
                    rest_s = now
                time.sleep(0.02)
        host.kill()
        host.wait()
        return {"fault_s": fault_s, "at_rest_s": rest_s}
    finally:
        server.send_signal(signal.SIGTERM)
        server.wait(timeout=10)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--watchdog-s", type=float, default=1.0)
    args = ap.parse_args()
    env = _env()
    os.environ["CAN_CONFIG"] = env["CAN_CONFIG"]  # this process observes on the same bus
    out: dict = {"benchmark": "host watchdog: death to fault and to rest",
                 "cpu_model": cpu_model(), "watchdog_s": args.watchdog_s,
                 "ramp_s": 20.0 / 30.0, "cases": {}}
    for protocol, how in (("scpi-table", "killed"), ("scpi-table", "hung"),
                          ("cia402", "killed")):
        runs = [one(protocol, how, args.watchdog_s, env) for _ in range(args.repeats)]
        out["cases"][f"{protocol} {how}"] = {
            key: (statistics.median(r[key] for r in runs)
                  if all(r[key] is not None for r in runs) else None)
            for key in ("fault_s", "at_rest_s")} | {"runs": runs}
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()

"""How long the runner goes without reading the IMU on hardware, with the chain fed in
the runner's thread against on a thread of its own (bench/chain_worker.py); prints JSON.

``bench sim serve imu --pty --table tcp:127.0.0.1:0 --speed S`` plays the hardware (a
stream that does not wait for its reader, as a real IMU's); a self-calibration runs on
it in this process through ``run_session``, as ``bench run`` without ``--sim`` does. Per
mode: the longest wall gaps between two IMU reads of the runner (no read: no command,
no signal check, no stop meanwhile), with the IMU time of each, and the wall time of
the chain's heavy step (the reverse and forward passes when the coarse alignment ends).

    python benchmarks/hardware_read_gaps.py [--speed 10] [--repeats 1] [--short]
"""

from __future__ import annotations

import argparse
import json
import queue
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from _common import cpu_model
from bench_compile import SHORT_SELFCAL

from bench.runner import Runner
from bench.session import run_session
from procedures._chain import AlignmentChain

SHORT = [f"procedure.self-calibration.{k}={v:g}" for k, v in SHORT_SELFCAL.items()]


def _serve(speed: float) -> tuple[subprocess.Popen, str, str]:
    proc = subprocess.Popen([sys.executable, "-m", "bench", "sim", "serve", "imu", "--pty",
                             "--speed", f"{speed:g}", "--table", "tcp:127.0.0.1:0"],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    lines: queue.Queue[str] = queue.Queue()
    assert proc.stdout is not None
    threading.Thread(target=lambda: [lines.put(x.strip()) for x in proc.stdout],
                     daemon=True).start()
    pty, table = lines.get(timeout=60), lines.get(timeout=60)
    return proc, pty, table.split()[1]


def _one(threaded: bool, speed: float, short: bool) -> dict:
    reads: list[tuple[float, float]] = []
    steps: list[float] = []
    read, run, after_coarse = Runner._read, Runner.run, AlignmentChain._after_coarse

    def timed_read(self, silence_s):
        batch = read(self, silence_s)
        reads.append((time.perf_counter(), self.t_s))
        return batch

    def run_as(self):
        self._threaded = threaded
        return run(self)

    def timed_after_coarse(self):
        t0 = time.perf_counter()
        after_coarse(self)
        steps.append(time.perf_counter() - t0)

    Runner._read, Runner.run = timed_read, run_as  # type: ignore[method-assign]
    AlignmentChain._after_coarse = timed_after_coarse  # type: ignore[method-assign]
    server, pty, table = _serve(speed)
    try:
        with tempfile.TemporaryDirectory() as d:
            code, res = run_session("self-calibration", Path(d) / "run", quiet=True, sets=[
                f"imu.port={pty}", f"table.port={table}", "imu.silence_s=5",
                *(SHORT if short else [])])
    finally:
        Runner._read, Runner.run = read, run  # type: ignore[method-assign]
        AlignmentChain._after_coarse = after_coarse  # type: ignore[method-assign]
        server.terminate()
        server.communicate(timeout=10)
    gaps = sorted(((b[0] - a[0], a[1]) for a, b in zip(reads, reads[1:])), reverse=True)
    return {"exit": code, "status": res.get("status"), "reads": len(reads),
            "largest_gaps_ms_at_imu_s": [[round(g * 1e3, 1), round(t, 2)] for g, t in gaps[:5]],
            "chain_step_s": [round(s, 3) for s in steps]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speed", type=float, default=10.0)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--short", action="store_true", help="the 216 s self-calibration path")
    args = ap.parse_args()
    modes: dict[str, list[dict]] = {"chain_in_runner_thread": [], "chain_on_own_thread": []}
    for _ in range(args.repeats):  # alternated, so a change of the machine's load shows
        modes["chain_in_runner_thread"].append(_one(False, args.speed, args.short))
        modes["chain_on_own_thread"].append(_one(True, args.speed, args.short))
    print(json.dumps({"benchmark": "hardware read gaps", "cpu_model": cpu_model(),
                      "speed": args.speed, "short_path": args.short, **modes}, indent=1))


if __name__ == "__main__":
    main()

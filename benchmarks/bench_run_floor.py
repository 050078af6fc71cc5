"""The least CPU a simulated wire nav-trial can cost, from its parts; prints one JSON.

A ``bench run nav-trial --sim`` does all that its ``bench replay`` does (decode the same
kvh1750 bytes, run the same chain, write the same report), and besides: simulate the
world, encode every frame with its CRC, and move the bytes over its link (loopback TCP,
``sim.imu_link``'s default). Each part is measured here at its own best, in one process
and one run:

- ``replay``: ``bench replay`` of one nav-trial run (CPU of the child process);
- ``world``: the simulated world's own stepping over the run's samples, in large
  chunks (the 16-position realistic case of benchmarks/bench_simulator.py);
- ``encode``: the kvh1750 encoder (frames and CRC-32) over those samples;
- ``tcp``: the run's bytes sent over loopback TCP by one process and read by another
  (CPU of both, the kernel's included); ``pty_cpu_s``, the same through a pty, is
  printed beside it (``sim.imu_link = "pty"``);
- ``record``: the run's Rerun recording, at least: its IMU block means (6 entities at
  20 rows a second) and one row an IMU second of the health counters and navigation
  errors (10 entities; the real recording has 160 more, the estimates and the table),
  handed to Rerun as one ``send_columns`` per entity and written to an .rrd (CPU of the
  process, Rerun's threads included);
- ``strapdown``: the strapdown kernel per sample (the unit of the #12 ratios).

``floor_over_strapdown`` is their sum per sample over the strapdown's: no wire run can
cost less without a cheaper replay. ``replay_marginal_over_strapdown`` is the replay's
CPU per sample once its start-up and report drop out (full against half navigation).

    python benchmarks/bench_run_floor.py [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import os
import pty
import resource
import socket
import statistics
import sys
import tempfile
import time
import tty
from pathlib import Path

from _common import cpu_model
from bench_runner_ratios import ROOT, bench, strapdown_s_per_sample, timed
from bench_simulator import run_case


def _replay_cpu(duration_s: float | None, repeats: int) -> tuple[float, int]:
    """Median replay CPU (s) of a nav-trial run, and its samples."""
    extra = [] if duration_s is None else ["--set", f"nav.duration_s={duration_s:g}"]
    with tempfile.TemporaryDirectory() as d:
        run_dir = Path(d) / "run"
        _, _, code = timed(bench("run", "nav-trial", "--sim", "-q", "--set",
                                 "imu.silence_s=10", *extra, "--out", str(run_dir)))
        if code != 0:
            raise SystemExit(f"bench run nav-trial --sim failed with exit {code}")
        samples = int(json.loads((run_dir / "result.json").read_text())["imu"]["samples"])
        cpus = []
        for k in range(repeats):
            _, cpu, code = timed(bench("replay", str(run_dir), "--out", f"{d}/replay{k}"))
            if code != 0:
                raise SystemExit(f"bench replay failed with exit {code}")
            cpus.append(cpu)
    return statistics.median(cpus), samples


def _encode_cpu(samples: int, repeats: int) -> float:
    import numpy as np

    from drivers.imu import kvh1750

    rng = np.random.default_rng(1)
    dth = rng.normal(0.0, 1e-5, (samples, 3))
    dv = rng.normal(0.0, 1e-3, (samples, 3)) + [0.0, 0.0, 0.049]
    chunk = 1000
    kvh1750.Encoder(200.0).encode(dth[:10], dv[:10])  # load the compiled kernels
    cpus = []
    for _ in range(repeats):
        enc = kvh1750.Encoder(200.0)
        c0 = time.thread_time()
        for i in range(0, samples, chunk):
            enc.encode(dth[i:i + chunk], dv[i:i + chunk])
        cpus.append(time.thread_time() - c0)
    return statistics.median(cpus)


def _pty_cpu(n_bytes: int) -> float:
    """CPU (s) of both ends moving ``n_bytes`` through a pty in 4 KB writes."""
    master, slave = pty.openpty()
    tty.setraw(slave)
    c0 = resource.getrusage(resource.RUSAGE_SELF)
    k0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    pid = os.fork()
    if pid == 0:
        os.close(slave)
        block, left = b"\x00" * 4096, n_bytes
        while left > 0:
            left -= os.write(master, block[:min(left, 4096)])
        time.sleep(0.5)
        os._exit(0)
    os.close(master)
    got = 0
    while got < n_bytes:
        got += len(os.read(slave, 1 << 16))
    os.waitpid(pid, 0)
    os.close(slave)
    c1 = resource.getrusage(resource.RUSAGE_SELF)
    child = resource.getrusage(resource.RUSAGE_CHILDREN)
    mine = (c1.ru_utime - c0.ru_utime) + (c1.ru_stime - c0.ru_stime)
    return mine + (child.ru_utime - k0.ru_utime) + (child.ru_stime - k0.ru_stime)


def _tcp_cpu(n_bytes: int) -> float:
    """CPU (s) of both ends moving ``n_bytes`` over loopback TCP in 64 KB sends."""
    server = socket.create_server(("127.0.0.1", 0))
    port = server.getsockname()[1]
    c0 = resource.getrusage(resource.RUSAGE_SELF)
    k0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    pid = os.fork()
    if pid == 0:
        server.close()
        with socket.create_connection(("127.0.0.1", port)) as out:
            block, left = b"\x00" * 65536, n_bytes
            while left > 0:
                left -= out.send(block[:min(left, 65536)])
        os._exit(0)
    conn, _ = server.accept()
    got = 0
    while got < n_bytes:
        got += len(conn.recv(1 << 16))
    os.waitpid(pid, 0)
    conn.close()
    server.close()
    c1 = resource.getrusage(resource.RUSAGE_SELF)
    child = resource.getrusage(resource.RUSAGE_CHILDREN)
    mine = (c1.ru_utime - c0.ru_utime) + (c1.ru_stime - c0.ru_stime)
    return mine + (child.ru_utime - k0.ru_utime) + (child.ru_stime - k0.ru_stime)


def _record_cpu(duration_s: float, repeats: int) -> float:
    """Median process CPU (s) of the least recording of a run of ``duration_s`` (above)."""
    import numpy as np
    import rerun as rr

    def cpu_s() -> float:
        use = resource.getrusage(resource.RUSAGE_SELF)
        return use.ru_utime + use.ru_stime

    imu_t = np.arange(1, int(duration_s * 20.0) + 1) / 20.0
    sec_t = np.arange(1, int(duration_s) + 1, dtype=float)
    entities = [(f"imu/{q}/{a}", imu_t) for q in ("gyro_deg_s", "accel_mps2")
                for a in "xyz"] + [(f"health/{k}", sec_t) for k in range(6)] \
        + [(f"nav/{k}", sec_t) for k in range(4)]
    cpus = []
    with tempfile.TemporaryDirectory() as d:
        for k in range(repeats):
            c0 = cpu_s()
            rec = rr.RecordingStream("rins-bench-floor")
            rec.set_sinks(rr.FileSink(f"{d}/floor{k}.rrd"))
            for path, t in entities:
                rec.send_columns(path, indexes=[rr.TimeColumn("imu_time", duration=t),
                                                rr.TimeColumn("wall_time", timestamp=t)],
                                 columns=rr.Scalars.columns(scalars=np.sin(t)))
            rec.flush(timeout_sec=60.0)
            rec.disconnect()
            cpus.append(cpu_s() - c0)
    return statistics.median(cpus)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args()
    sys.path.insert(0, str(ROOT))
    replay, samples = _replay_cpu(None, args.repeats)
    half, half_samples = _replay_cpu(5940.0, args.repeats)
    kernel = strapdown_s_per_sample(samples, args.repeats)
    duration = samples / 200.0
    run_case("realistic_16pos", 10.0, 10000)  # load the world kernel
    world = statistics.median(run_case("realistic_16pos", duration, 10000)[1]
                              for _ in range(args.repeats))
    encode = _encode_cpu(samples, args.repeats)
    pty_s = statistics.median(_pty_cpu(samples * 36) for _ in range(args.repeats))
    tcp_s = statistics.median(_tcp_cpu(samples * 36) for _ in range(args.repeats))
    record = _record_cpu(duration, args.repeats)
    parts = {"replay": replay, "world": world, "encode": encode, "tcp": tcp_s,
             "record": record}
    unit = samples * kernel
    print(json.dumps({
        "benchmark": "wire nav-trial CPU floor", "cpu_model": cpu_model(),
        "cpus": os.cpu_count(), "load_average": os.getloadavg(), "repeats": args.repeats,
        "samples": samples, "strapdown_per_sample_us": kernel * 1e6,
        "cpu_s": parts, "over_strapdown": {k: v / unit for k, v in parts.items()},
        "pty_cpu_s": pty_s,
        "floor_over_strapdown": sum(parts.values()) / unit,
        "replay_marginal_over_strapdown":
            (replay - half) / (samples - half_samples) / kernel,
        "target_cpu_per_sample_over_strapdown": 20.0}, indent=1))


if __name__ == "__main__":
    main()

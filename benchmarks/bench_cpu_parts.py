"""The nav-trial's CPU per sample with no runner at all: a floor for #12's
``cpu_per_sample_over_strapdown`` that no runner can go below; prints one JSON object.

Each repeat starts a fresh interpreter (``--child``) that does only what every
``bench run nav-trial --sim`` must do by the method, the output contract (spec/cli.md)
and the standards (a real socket between the serial driver and the simulated IMU), in
large blocks, each part timed by the CPU of the whole process (``time.process_time``:
every thread, Rerun's and the link's writer's included):

- ``imports``: the libraries a run needs: numpy, numba (the compiled loops), pydantic
  (the settings), pyserial (the wire), matplotlib's Agg figures (report.md's PNG plots)
  and rerun (recording.rrd);
- ``config``: the project's modules, the resolved settings, the path, the world;
- ``world``: the simulated world stepped over the nav-trial's path in blocks of
  ``BLOCK`` samples, each path step applied at its sample; noise and truth included, its
  kernels loaded from numba's cache;
- ``encode``: those samples as kvh1750 frames;
- ``link``: the frames over loopback TCP, written by a thread, read in 64 KiB reads, as a
  ``--sim`` run's IMU link is by default (``sim.imu_link = "tcp"``: a serial device
  server); ``pty_instead_of_tcp_cpu_s``: the same bytes through a raw pty
  (``sim.imu_link = "pty"``), for comparison;
- ``raw``: the bytes written to raw/imu.bin; ``decode``: the frames decoded (both in
  blocks of ``BLOCK`` samples, not read by read);
- ``chain``: the nav-trial's chain (the self-calibration alignment, then the strapdown
  with the compensation) fed those blocks, without the simulated truth, and its result;
- ``report``: report.md with its figures;
- ``recording``: recording.rrd with the IMU's block means only.

A run does more: the lockstep, the table's commands and status readings, the truth,
the live estimates and readings, the monitoring, the result files, the bring-up. So
the parts' sum is a floor: a runner that cost nothing more would still read it. Each
child then measures the ratio's unit, the strapdown kernel's seconds per sample
(bench_runner_ratios.StrapdownProbe), over as many samples. The same sitting runs
``--runs`` real ``bench run nav-trial --sim`` (and their replays), alternating with
the children, each with its own unit measured before and after
(bench_runner_ratios.run_and_replay).

    python benchmarks/bench_cpu_parts.py [--repeats 3] [--runs 3]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import statistics
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

from _common import cpu_model

BLOCK = 20_000  # samples per chain feed and per recording batch
TARGET = 20.0  # #12's target for cpu_per_sample_over_strapdown
PARTS = ("imports", "config", "world", "encode", "link", "raw", "decode", "chain", "report",
         "recording")


class _Clock:
    """CPU seconds of the process (all its threads) added up by part."""

    def __init__(self) -> None:
        self.parts: dict[str, float] = dict.fromkeys(PARTS, 0.0)

    @contextlib.contextmanager
    def part(self, name: str) -> Iterator[None]:
        t0 = time.process_time()
        try:
            yield
        finally:
            self.parts[name] += time.process_time() - t0


def _world_blocks(world, path, n_total: int, clock: _Clock):
    """The world stepped to each path step's sample, the step applied there (as
    bench/simulate.py run_path does), in blocks of at most ``BLOCK`` samples; yields
    each block's increments. ``world``'s CPU is added up by ``clock``."""
    import math

    rate = world.rate_hz
    for axis in (1, 2):
        world.enable(axis)
    steps = [(min(int(math.ceil(s.at_s * rate - 1e-9)), n_total), s) for s in path.steps]
    for k, step in [*steps, (n_total, None)]:
        while world.sample_index < k:
            with clock.part("world"):
                s = world.step(min(BLOCK, k - world.sample_index))
            yield s.dtheta_rad, s.dv_mps
        if step is not None:
            world.set_limits(int(step.axis), step.max_rate_deg_s, step.max_accel_deg_s2)
            if step.command == "move_by":
                world.move_by(int(step.axis), step.value_deg)
            else:
                world.move_to(int(step.axis), step.value_deg)


def _through_pty(blocks: list[bytes]) -> list[bytes]:
    """The bytes written to a raw pty's master by a thread, as the simulated serial IMU
    does with ``sim.imu_link = "pty"``, and read from its slave here, as the serial
    driver does (reads of up to 64 KiB; a pty hands over about 4 KB a read): the chunks
    read."""
    import os
    import pty
    import threading
    import tty

    master, slave = pty.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    total = sum(len(b) for b in blocks)

    def write() -> None:
        for b in blocks:
            view = memoryview(b)
            while view:
                view = view[os.write(master, view):]

    writer = threading.Thread(target=write)
    writer.start()
    chunks, got = [], 0
    while got < total:
        chunks.append(os.read(slave, 65536))
        got += len(chunks[-1])
    writer.join()
    os.close(master)
    os.close(slave)
    return chunks


def _through_tcp(blocks: list[bytes]) -> list[bytes]:
    """The bytes sent by a thread over a loopback TCP connection, as the simulated IMU
    serves them, and received here in reads of up to 64 KiB: the chunks read."""
    import socket
    import threading

    with socket.create_server(("127.0.0.1", 0)) as server:
        client = socket.create_connection(server.getsockname())
        peer, _ = server.accept()
        total = sum(len(b) for b in blocks)
        writer = threading.Thread(target=lambda: [peer.sendall(b) for b in blocks])
        writer.start()
        chunks, got = [], 0
        while got < total:
            chunks.append(client.recv(65536))
            got += len(chunks[-1])
        writer.join()
        client.close()
        peer.close()
    return chunks


def child(out_dir: Path, strapdown_repeats: int) -> dict:
    """The parts, in this fresh process, then the strapdown's seconds per sample."""
    clock = _Clock()
    with clock.part("imports"):
        import matplotlib.backends.backend_agg  # noqa: F401 - what report.md's PNGs need
        import numba  # noqa: F401
        import numpy  # noqa: F401
        import pydantic  # noqa: F401
        import rerun  # noqa: F401
        import serial  # noqa: F401
        from matplotlib.figure import Figure  # noqa: F401

    with clock.part("config"):
        from bench.live import LiveView
        from bench.result import build_result, imu_group
        from bench.run_report import write_run_report
        from bench.simulate import resolved_cfg
        from drivers.imu import kvh1750
        from drivers.sim.scenario import SimSettings
        from drivers.sim.world import World
        from procedures import registry

        cfg = resolved_cfg("paper")
        module = registry.get("nav-trial")
        path = module.build_path(cfg)
        world = World(SimSettings.from_config(cfg))
        n_total = int(round(path.duration_s * world.rate_hz))
        encoder, decoder = kvh1750.Encoder(world.rate_hz), kvh1750.Decoder(world.rate_hz)
        chain = module.make_chain(cfg)
        view = LiveView(out_dir, held=True)  # as bench/session.py makes a run's
        (out_dir / "raw").mkdir()

    blocks = []
    for dtheta, dv in _world_blocks(world, path, n_total, clock):
        with clock.part("encode"):
            blocks.append(encoder.encode(dtheta, dv))
    with clock.part("link"):  # the reads, then joined, to be handled in blocks as well
        data = memoryview(b"".join(_through_tcp(blocks)))
    t0 = time.process_time()
    pty_bytes = sum(len(c) for c in _through_pty(blocks))
    pty_s = time.process_time() - t0
    del blocks
    samples, frame_bytes = 0, len(data) // n_total
    with open(out_dir / "raw" / "imu.bin", "wb") as raw:
        for k in range(0, len(data), BLOCK * frame_bytes):
            chunk = data[k:k + BLOCK * frame_bytes]
            with clock.part("raw"):
                raw.write(chunk)
            with clock.part("decode"):
                batch = decoder.feed(chunk)
            with clock.part("chain"):
                chain.feed(batch)
            with clock.part("recording"):
                view.log_imu(batch)
            samples += len(batch)
    with clock.part("chain"):
        processing = dict(chain.result())
    with clock.part("report"):
        result = build_result("nav-trial", "completed", None, "sim", path.duration_s,
                              imu_group(world.rate_hz, samples, decoder.health), processing)
        write_run_report(out_dir, result, chain, path)
    with clock.part("recording"):
        view.close(timeout_s=60.0)

    from bench_runner_ratios import StrapdownProbe

    probe = StrapdownProbe(strapdown_repeats)
    probe.prepare(samples)
    return {"samples": samples, "cpu_s": clock.parts, "pty_instead_of_tcp_cpu_s": pty_s,
            "pty_bytes": pty_bytes, "strapdown_s_per_sample": probe.measure(),
            "report_written": (out_dir / "report.md").is_file(),
            "recording_bytes": (out_dir / "recording.rrd").stat().st_size}


def _floor_once() -> dict:
    """One child's parts, in CPU seconds and in units of the strapdown."""
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        proc = subprocess.run([sys.executable, __file__, "--child", d], capture_output=True,
                              text=True)
    if proc.returncode != 0:
        raise SystemExit(f"the floor's child failed: {proc.stderr.strip()[-500:]}")
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    unit = got["samples"] * got["strapdown_s_per_sample"]
    got["units"] = {p: got["cpu_s"][p] / unit for p in PARTS}
    got["floor_over_strapdown"] = sum(got["units"].values())
    return got


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3, help="children measuring the floor")
    ap.add_argument("--runs", type=int, default=3, help="real runs beside it (0: none)")
    ap.add_argument("--child", metavar="OUT_DIR", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(child(Path(args.child), strapdown_repeats=5)))
        return
    floors, runs = [], None
    for i in range(max(args.repeats, args.runs)):  # floor and runs alternate
        if i < args.repeats:
            floors.append(_floor_once())
        if i < args.runs:
            from bench_runner_ratios import StrapdownProbe, run_and_replay

            one = run_and_replay("nav-trial", 1, probe=StrapdownProbe(5))
            runs = runs or []
            runs.append(one)
    floor = statistics.median(f["floor_over_strapdown"] for f in floors)
    out = {
        "benchmark": "nav-trial CPU per sample: the floor with no runner, by part",
        "cpu_model": cpu_model(), "repeats": args.repeats, "samples": floors[0]["samples"],
        "target_cpu_per_sample_over_strapdown": TARGET,
        "floor_over_strapdown": round(floor, 2),
        "floor_over_target": round(floor / TARGET, 3),
        "parts_over_strapdown": {p: round(statistics.median(f["units"][p] for f in floors), 2)
                                 for p in PARTS},
        "parts_cpu_s": {p: round(statistics.median(f["cpu_s"][p] for f in floors), 3)
                        for p in PARTS},
        "strapdown_ns_per_sample": [round(1e9 * f["strapdown_s_per_sample"], 1)
                                    for f in floors],
        "floor_each": [round(f["floor_over_strapdown"], 2) for f in floors],
        "pty_instead_of_tcp_over_strapdown": round(statistics.median(
            f["pty_instead_of_tcp_cpu_s"] / (f["samples"] * f["strapdown_s_per_sample"])
            for f in floors), 2),
        "recording_bytes": floors[0]["recording_bytes"],
    }
    if runs:
        each = [r["cpu_per_sample_over_strapdown_each"][0] for r in runs]
        run = statistics.median(each)
        out.update({"run_over_strapdown": round(run, 2), "run_each": each,
                    "run_cpu_s_each": [round(r["run_cpu_s"], 2) for r in runs],
                    "runner_share_over_strapdown": round(run - floor, 2)})
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()

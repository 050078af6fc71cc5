"""``bench imu read``: the technician's "is it alive" check of a live IMU (cli.md)."""

from __future__ import annotations

import argparse
import json
import math
import time

from bench.commands.arg_types import positive_int
from drivers.errors import UsageError


def register(subparsers) -> None:
    p = subparsers.add_parser("imu", help="talk to an IMU by hand",
                              description="Talk to an IMU by hand.")
    sub = p.add_subparsers(dest="imu_command", metavar="SUBCOMMAND")
    r = sub.add_parser(
        "read", help="read a live IMU for a while and print its health",
        description="Read --seconds of IMU time (seconds x rate sample slots, received or "
                    "lost) and print frame counts, CRC failures, gaps, the measured rate and "
                    "mean outputs. Stops early when the port closes.")
    r.add_argument("--port", required=True,
                   help="pyserial URL (/dev/ttyUSB0, /dev/pts/3, socket://127.0.0.1:9000) or "
                        "can://<interface>/<channel>")
    r.add_argument("--protocol", default="kvh1750", help="kvh1750 | stim300 | can-imu")
    r.add_argument("--rate", type=float, default=None, metavar="HZ",
                   help="sample rate: set on a kvh1750 that answers commands, stated for "
                        "the others (default: asked, else 200)")
    r.add_argument("--seconds", type=float, default=5.0, metavar="S",
                   help="IMU time to read (default 5)")
    r.add_argument("--baudrate", type=positive_int, default=921600,
                   help="serial baud rate (default 921600)")
    r.add_argument("--timeout", type=float, default=1.0, metavar="S",
                   help="silence after which the IMU counts as silent (exit 4)")
    r.add_argument("--json", action="store_true", help="print one JSON object")
    r.set_defaults(func=run_read)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def read_imu(imu, seconds: float, rate_hz: float | None, timeout_s: float) -> dict:
    """Read ``seconds`` of IMU time from an unopened driver; the cli.md summary."""
    import numpy as np

    from drivers.errors import DeviceError
    from drivers.imu.base import ImuBatch

    with imu:
        rate = imu.configure(rate_hz)
        _check_slots(seconds, rate)
        n_slots = int(round(seconds * rate))
        batches, last, t0 = [], -1, time.monotonic()
        while last < n_slots - 1:
            try:
                batch = imu.read(timeout_s)
            except EOFError:
                break
            if len(batch):
                last = int(batch.index[-1])
                keep = batch.index < n_slots
                batches.append(ImuBatch(batch.index[keep], batch.dtheta_rad[keep],
                                        batch.dv_mps[keep], batch.status[keep],
                                        batch.counter[keep], batch.temperature_c[keep], rate))
        wall_s = time.monotonic() - t0
        health = imu.health
    data = ImuBatch.concat(batches)
    if not len(data):
        raise DeviceError(f"IMU on '{getattr(imu, 'port_url', getattr(imu, 'url', '?'))}': "
                          f"no valid {imu.protocol} frame in {seconds:g} s")
    slots = min(last + 1, n_slots)
    frames = len(data)
    invalid = min(health.invalid_samples, slots - frames)
    return {
        "protocol": imu.protocol, "frames": frames,
        "rate_hz": int(rate) if float(rate).is_integer() else rate,  # 200, as cli.md
        "crc_errors": health.crc_errors, "lost_samples": slots - frames - invalid,
        "resyncs": health.resyncs, "invalid_samples": invalid,
        "duplicates": health.duplicates,
        "mean_gyro_rad_s": (np.mean(data.dtheta_rad, axis=0) * rate).tolist(),
        "mean_accel_mps2": (np.mean(data.dv_mps, axis=0) * rate).tolist(),
        "slots": slots, "measured_rate_hz": slots / wall_s if wall_s > 0 else None,
        "bytes_received": health.bytes_received,
    }


def strict_json(value):
    """JSON-safe: a number that is not finite is null (``json.dumps`` would print NaN)."""
    if isinstance(value, dict):
        return {k: strict_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [strict_json(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _check_slots(seconds: float, rate_hz: float) -> None:
    """UsageError (exit 2) for a --seconds that holds no sample slot at ``rate_hz``."""
    if int(round(seconds * rate_hz)) < 1:
        raise UsageError(f"--seconds {seconds:g}: less than one sample slot at "
                         f"{rate_hz:g} Hz; expected at least {1.0 / rate_hz:g} s")


def _check_number(flag: str, value: float | None, what: str) -> None:
    if value is not None and not (math.isfinite(value) and value > 0):
        raise UsageError(f"{flag} {value}: expected {what}")


def run_read(args: argparse.Namespace) -> int:
    from drivers.imu import open_imu

    _check_number("--seconds", args.seconds, "a positive finite duration in s")
    _check_number("--rate", args.rate, "a positive finite rate in Hz")
    _check_number("--timeout", args.timeout, "a positive finite time in s")
    if args.rate is not None:  # known before the port opens; else once the IMU says it
        _check_slots(args.seconds, args.rate)
    imu = open_imu(args.protocol, args.port, baudrate=args.baudrate, rate_hz=args.rate)
    out = read_imu(imu, args.seconds, args.rate, args.timeout)
    if args.json:
        print(json.dumps(strict_json(out), allow_nan=False))
        return 0
    g, a = out["mean_gyro_rad_s"], out["mean_accel_mps2"]
    measured = out["measured_rate_hz"]
    measured_text = "no rate" if measured is None else f"{measured:.1f} Hz"
    print(f"{out['protocol']} on {args.port}: {out['rate_hz']:g} Hz configured, "
          f"{measured_text} measured over {out['slots']} slots")
    print(f"frames {out['frames']}  crc_errors {out['crc_errors']}  "
          f"lost_samples {out['lost_samples']}  resyncs {out['resyncs']}  "
          f"invalid_samples {out['invalid_samples']}  duplicates {out['duplicates']}")
    print("mean gyro  rad/s: " + "  ".join(f"{v:+.6e}" for v in g))
    print("mean accel m/s^2: " + "  ".join(f"{v:+.6f}" for v in a))
    return 0

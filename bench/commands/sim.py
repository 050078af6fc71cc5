"""``bench sim serve imu|table``: simulated devices on a pty, loopback TCP or a CAN bus,
so another program (or another ``bench``) can talk to them as to hardware (cli.md)."""

from __future__ import annotations

import argparse
import json
import signal
import sys
from pathlib import Path

from bench.commands.arg_types import non_negative, positive, probability


def register(subparsers) -> None:
    p = subparsers.add_parser("sim", help="simulated hardware",
                              description="Run simulated devices.")
    sub = p.add_subparsers(dest="sim_command", metavar="SUBCOMMAND")
    serve = sub.add_parser("serve", help="serve a simulated device",
                           description="Serve a simulated device and print its address.")
    dev = serve.add_subparsers(dest="device", metavar="DEVICE")

    imu = dev.add_parser("imu", help="a simulated IMU speaking real frames",
                         description="Serve a simulated IMU; prints the address on the "
                                     "first line of stdout.")
    where = imu.add_mutually_exclusive_group()
    where.add_argument("--pty", action="store_true", help="serve on a new pty (default)")
    where.add_argument("--tcp", metavar="HOST:PORT", help="serve on loopback TCP (port 0: any)")
    where.add_argument("--can", metavar="URL", help="can-imu on can://<interface>/<channel>")
    imu.add_argument("--protocol", default="kvh1750", help="kvh1750 | stim300 | can-imu")
    _world_args(imu)
    imu.add_argument("--corrupt-rate", type=probability, default=0.0, metavar="R",
                     help="probability that a byte is corrupted")
    imu.add_argument("--drop-rate", type=probability, default=0.0, metavar="R",
                     help="probability that a frame is dropped")
    imu.add_argument("--invalid-rate", type=probability, default=0.0, metavar="R",
                     help="probability that a sample's own status marks its gyros invalid")
    imu.add_argument("--nan-rate", type=probability, default=0.0, metavar="R",
                     help="probability that a sample's gyro x is NaN (kvh1750)")
    imu.add_argument("--duplicate-rate", type=probability, default=0.0, metavar="R",
                     help="probability that a sample is sent twice")
    imu.add_argument("--silence-at", type=non_negative, default=None, metavar="T",
                     help="IMU time (s) at which the IMU falls silent")
    imu.add_argument("--silence", type=non_negative, default=0.0, metavar="S",
                     help="how long it stays silent (s of IMU time)")
    imu.add_argument("--fault-seed", type=int, default=0, help="seed of the fault draws")
    imu.add_argument("--axes", default="xyz", metavar="MAP",
                     help="wiring of the sensor axes as reported, e.g. yxz (x and y "
                          "swapped) or x-yz (y reversed); default xyz")
    imu.add_argument("--mute", action="store_true",
                     help="answer no configuration commands (stream at once)")
    imu.add_argument("--seconds", type=positive, default=None, metavar="S",
                     help="serve S s of IMU time (after the last =CONFIG,0), then close")
    imu.add_argument("--report", metavar="FILE",
                     help="write what was injected (JSON) to FILE at exit")
    imu.add_argument("--table", metavar="WHERE",
                     help="also serve the turntable on the same world: 'pty', 'tcp:HOST:PORT' "
                          "(scpi-table) or a can:// URL (cia402)")
    imu.set_defaults(func=run_serve_imu)

    table = dev.add_parser("table", help="a simulated turntable",
                           description="Serve a simulated turntable (scpi-table on TCP or "
                                       "pty, cia402 on CAN); prints the address.")
    twhere = table.add_mutually_exclusive_group()
    twhere.add_argument("--tcp", metavar="HOST:PORT", help="scpi-table on TCP (default "
                                                           "127.0.0.1:9888)")
    twhere.add_argument("--pty", action="store_true", help="scpi-table on a new pty")
    twhere.add_argument("--can", metavar="URL", help="cia402 drives on a can:// bus")
    _world_args(table)
    table.set_defaults(func=run_serve_table)
    serve.set_defaults(func=lambda args: (serve.print_help(), 2)[1])
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def _world_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default="paper", help="paper | realistic | disturbed | lab")
    p.add_argument("--seed", type=int, default=1, help="seed of the simulated world")
    p.add_argument("--rate", type=positive, default=200.0, metavar="HZ", help="IMU rate")
    p.add_argument("--speed", type=positive, default=None, metavar="X",
                   help="X times real time (default: as fast as the reader reads; real "
                        "time for a table alone and for CAN)")


def _world(args: argparse.Namespace):
    from drivers.errors import UsageError
    from drivers.sim.scenario import SimSettings
    from drivers.sim.world import World

    imu = {"rate_hz": args.rate}
    if getattr(args, "protocol", None):  # the rates it allows are the protocol's
        imu["protocol"] = args.protocol
    cfg = {"imu": imu, "sim": {"scenario": args.scenario, "seed": args.seed}}
    try:
        return World(SimSettings.from_config(cfg))
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def _start_table(world, where: str, option: str = "--table"):
    from drivers.errors import UsageError

    if where.startswith("can://"):
        from drivers.sim.table_cia402 import serve_cia402

        return serve_cia402(world, url=where)
    from drivers.sim.table_scpi import serve_scpi

    if where == "pty":
        return serve_scpi(world, pty=True)
    if where.startswith("tcp:"):
        return serve_scpi(world, tcp=where[4:])
    raise UsageError(f"{option} '{where}': expected "
                     + ("can://iface/channel" if option == "--can" else
                        "pty, tcp:HOST:PORT or can://iface/channel"))


def _check_speed(speed: float | None) -> None:
    """--speed by the rule of sim.speed (settings.sections.speed_problem): exit 2."""
    from bench.settings.sections import speed_problem
    from drivers.errors import UsageError

    problem = None if speed is None else speed_problem(speed)
    if problem is not None:
        raise UsageError(f"--speed {speed:g}: {problem}")


def _on_sigterm(*_: object) -> None:
    raise KeyboardInterrupt


def run_serve_imu(args: argparse.Namespace) -> int:
    from bench.run_record import check_out_file
    from drivers.sim.imu_emulator import ImuFaults, serve_imu

    _check_speed(args.speed)
    if args.report:  # before serving: a report that cannot be written is known now
        check_out_file(Path(args.report), "a JSON file for the injection report",
                       replace=True, option="--report")

    faults = ImuFaults(corrupt_rate=args.corrupt_rate, drop_rate=args.drop_rate,
                       invalid_rate=args.invalid_rate, nan_rate=args.nan_rate,
                       duplicate_rate=args.duplicate_rate,
                       silence_at_s=args.silence_at, silence_s=args.silence,
                       seed=args.fault_seed, answer_commands=not args.mute, axes=args.axes)
    world = _world(args)
    table = _start_table(world, args.table) if args.table else None
    server = serve_imu(world, args.protocol, pty=not (args.tcp or args.can), tcp=args.tcp,
                       can_url=args.can, speed=args.speed, faults=faults, seconds=args.seconds)
    print(server.url, flush=True)
    if table is not None:
        print(f"table {table.url}", flush=True)
    signal.signal(signal.SIGTERM, _on_sigterm)
    code = 0
    try:
        while not server.wait(0.2):
            pass
    except KeyboardInterrupt:
        code = 3
    finally:
        server.close()
        if table is not None:
            table.close()
        if args.report:
            try:
                with open(args.report, "w", encoding="utf-8") as f:
                    json.dump(server.injected.to_dict(), f)
            except OSError as exc:  # the directory went away meanwhile, the disk is full
                print(f"bench: --report {args.report}: cannot be written "
                      f"({exc.strerror or exc})", file=sys.stderr)
                code = code or 2
    print(json.dumps({"injected": server.injected.expected(),
                      "sent": server.injected.sent}), file=sys.stderr)
    return code


def run_serve_table(args: argparse.Namespace) -> int:
    from drivers.sim.table_common import WorldClock

    _check_speed(args.speed)
    world = _world(args)
    where = args.can or ("pty" if args.pty else f"tcp:{args.tcp or '127.0.0.1:9888'}")
    server = _start_table(world, where, "--can" if args.can else "--table")
    clock = WorldClock(world, world.rate_hz, speed=args.speed or 1.0,
                       on_tick=getattr(server, "tick", None)).start()
    print(server.url, flush=True)
    signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        signal.pause()
    except KeyboardInterrupt:
        return 3
    finally:
        clock.stop()
        server.close()
    return 0

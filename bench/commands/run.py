"""``bench run <procedure>``: run a procedure on real or simulated hardware (cli.md)."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path as FsPath

from bench.commands.arg_types import non_negative, path_name


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "run", help="run a procedure on real or simulated hardware",
        description="Run a procedure: drive its rotation path on the turntable while "
                    "reading the IMU, process the data as it arrives, and write result.json, "
                    "config.toml, raw/ and report.md in the output directory. "
                    "Exit codes: 0 completed, 2 bad usage/config, 3 aborted, 4 hardware fault.")
    p.add_argument("procedure", help="procedure name (see `bench procedures`)")
    p.add_argument("--sim", action="store_true",
                   help="use simulated IMU and turntable (wire-level emulators by default)")
    p.add_argument("--config", metavar="FILE", help="TOML configuration file")
    p.add_argument("--out", metavar="DIR", type=path_name, help="output directory "
                   "(default runs/<procedure>-<timestamp>)")
    p.add_argument("--seed", type=int, help="seed of the simulation (sim.seed)")
    p.add_argument("--speed", type=non_negative,
                   help="pace simulated devices at X times real time (default: as fast as read)")
    view = p.add_mutually_exclusive_group()
    view.add_argument("--live", action="store_true", help="open a Rerun viewer")
    view.add_argument("--connect", metavar="URL", help="stream to a running Rerun viewer")
    view.add_argument("--serve", action="store_true",
                      help="serve the live view on loopback (gRPC + web viewer)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override one config key, e.g. --set sim.scenario=realistic")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress line")
    p.set_defaults(func=handle)


def default_out_dir(procedure: str) -> FsPath:
    """runs/<procedure>-<timestamp>, with -2, -3, ... when that one is taken."""
    base = FsPath("runs") / f"{procedure}-{time.strftime('%Y%m%d-%H%M%S')}"
    out, n = base, 1
    while out.exists():
        n += 1
        out = base.with_name(f"{base.name}-{n}")
    return out


def handle(args: argparse.Namespace) -> int:
    from bench.session import run_session

    sink, url = "none", None
    if args.live:
        sink = "live"
    elif args.connect is not None:
        sink, url = "connect", _viewer_url(args.connect)
    elif args.serve:
        sink = "serve"
    out_dir = FsPath(args.out) if args.out is not None else default_out_dir(args.procedure)
    from procedures import registry

    module = registry.multi_run(args.procedure)  # also: an unknown name stops here (exit 2)
    if module is not None:  # a procedure made of several runs (compare)
        import json

        from bench import settings
        from bench.run_record import check_config_file, check_out_dir
        from bench.signals import PROCESS

        check_out_dir(out_dir)
        check_config_file(args.config)
        cfg = settings.load_config(args.config, list(args.set), seed=args.seed,
                                 speed=args.speed, sim=args.sim)
        out_dir.mkdir(parents=True, exist_ok=True)
        PROCESS.enter("running")
        code = module.run(cfg, out_dir, args)
        result_path = out_dir / "result.json"
        result = json.loads(result_path.read_text()) if result_path.exists() else {}
    else:
        code, result = run_session(args.procedure, out_dir, config_file=args.config,
                                   sets=args.set, seed=args.seed, speed=args.speed,
                                   sim=args.sim, live_sink=sink, live_url=url,
                                   quiet=args.quiet)
    stream = sys.stdout if code == 0 else sys.stderr
    if result.get("status") == "completed" or (code == 0 and "status" not in result):
        print(f"bench: {args.procedure} completed; result in {out_dir}/result.json",
              file=stream)
    else:
        print(f"bench: {args.procedure} {result.get('status')}: {result.get('reason')} "
              f"(result in {out_dir}/result.json)", file=stream)
    return code


def _viewer_url(url: str) -> str:
    """--connect's URL if it can be a Rerun viewer's gRPC address; else exit 2 (one that
    is well formed and answers nothing is a warning: the run goes on, recorded)."""
    from bench.errors import ConfigError
    from bench.live_sinks import viewer_address

    if viewer_address(url) is None:
        raise ConfigError(f"--connect {url!r}: expected a Rerun viewer's address, "
                          "rerun+http://HOST:PORT/proxy (e.g. rerun+http://127.0.0.1:9876/"
                          "proxy)")
    return url

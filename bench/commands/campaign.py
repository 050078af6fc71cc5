"""``bench campaign run|report|replay``: Monte Carlo and re-processing on Dask distributed."""

from __future__ import annotations

import argparse
from pathlib import Path as FsPath

from bench.commands.arg_types import path_name


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "campaign", help="run many seeded cases on Dask, report their statistics, "
                         "re-process recorded runs",
        description="Campaigns: a spec's cases (grid x seeds) as tasks on Dask distributed "
                    "(docs/campaigns.md).")
    csub = p.add_subparsers(dest="campaign_command", metavar="SUBCOMMAND")
    p.set_defaults(func=lambda args: _usage(p))

    r = csub.add_parser(
        "run", help="run a campaign spec's cases (resumable)",
        description="Run every case of SPEC (the cartesian product of its grid, times its "
                    "seeds) as a task on Dask distributed: a LocalCluster on 127.0.0.1 "
                    "unless --scheduler names one. Every case is validated first (exit 2 "
                    "naming the case and the key, nothing run). Results go to "
                    "DIR/cases/<case-id>/result.json and DIR/cases.parquet; running the "
                    "same command again skips the finished cases. DIR must be new or "
                    "empty, or this spec's own campaign directory (DIR/campaign.json): "
                    "another spec, a file or an unrelated non-empty directory is refused "
                    "(exit 2). Exit 0 when every case completed, else the most severe exit "
                    "code among the failed cases.")
    r.add_argument("spec", metavar="SPEC.toml", help="campaign spec (see campaigns/)")
    r.add_argument("--out", type=path_name, metavar="DIR", required=True,
                   help="campaign directory: new or empty, or this spec's to resume it")
    r.add_argument("--workers", type=int, metavar="N",
                   help="worker processes of the local cluster (default: the cores)")
    r.add_argument("--scheduler", metavar="ADDRESS",
                   help="an existing Dask scheduler, e.g. tcp://10.0.0.5:8786 (the workers "
                        "must see DIR when keep_raw = true)")
    r.add_argument("--dashboard", action="store_true",
                   help="serve Dask's dashboard on 127.0.0.1 and print its address")
    r.set_defaults(func=handle_run)

    rep = csub.add_parser("report", help="statistics of a campaign: report.md and plots",
                          description="Write DIR/report.md with PNG plots from "
                                      "DIR/cases.parquet.")
    rep.add_argument("dir", metavar="DIR", help="campaign directory")
    rep.add_argument("--nominal", metavar="DIR2",
                     help="another campaign whose RMS per term is the nominal one: each "
                          "grid axis value's RMS is set against it")
    rep.set_defaults(func=handle_report)

    rp = csub.add_parser(
        "replay", help="re-process recorded runs with today's code, on Dask",
        description="Re-run the processing of each recorded run (as `bench replay` does) as "
                    "a task on Dask distributed, and tabulate every figure's change against "
                    "the run's recorded result.json.")
    rp.add_argument("runs", nargs="+", metavar="RUN_DIR", help="recorded run directories")
    rp.add_argument("--out", type=path_name, metavar="DIR", required=True,
                    help="where to write: a new or empty directory")
    rp.add_argument("--workers", type=int, metavar="N", help="local worker processes")
    rp.add_argument("--scheduler", metavar="ADDRESS", help="an existing Dask scheduler")
    rp.set_defaults(func=handle_replay)


def _usage(p: argparse.ArgumentParser) -> int:
    p.print_help()
    return 2


def _positive(n: int | None, flag: str) -> None:
    from bench.errors import ConfigError

    if n is not None and n < 1:
        raise ConfigError(f"{flag} {n}: expected at least 1")


def handle_run(args: argparse.Namespace) -> int:
    from bench.campaign.engine import run_campaign
    from bench.campaign.spec import load_spec, validate

    _positive(args.workers, "--workers")
    if args.scheduler:
        check_scheduler(args.scheduler)
    spec = load_spec(args.spec)
    cases = validate(spec)
    out = FsPath(args.out)
    summary = run_campaign(spec, cases, out, workers=args.workers,
                           scheduler=args.scheduler, dashboard=args.dashboard)
    print(f"bench: campaign {summary['completed']} completed, {summary['failed']} failed "
          f"of {summary['cases']} cases ({summary['ran']} run now); table in "
          f"{out}/cases.parquet")
    return int(summary["exit_code"])


def handle_report(args: argparse.Namespace) -> int:
    from bench.campaign.report import write_campaign_report

    path = write_campaign_report(FsPath(args.dir),
                                 FsPath(args.nominal) if args.nominal else None)
    print(f"bench: campaign report in {path}")
    return 0


def handle_replay(args: argparse.Namespace) -> int:
    from bench.campaign.replay import replay_runs

    _positive(args.workers, "--workers")
    if args.scheduler:
        check_scheduler(args.scheduler)
    summary = replay_runs([FsPath(r) for r in args.runs], FsPath(args.out),
                          workers=args.workers, scheduler=args.scheduler)
    print(f"bench: replayed {summary['replayed']} of {summary['runs']} runs; changes in "
          f"{args.out}/changes.md")
    return int(summary["exit_code"])


def check_scheduler(address: str) -> None:
    """ConfigError (exit 2) when ``address`` cannot be a Dask scheduler's address (no
    port, an unknown protocol): said before any directory is made or case validated."""
    from distributed.comm.addressing import parse_address, parse_host_port
    from distributed.comm.registry import backends

    from bench.errors import ConfigError

    try:
        scheme, location = parse_address(address)
        if scheme not in backends:
            raise ValueError(f"unknown protocol {scheme!r}")
        if scheme != "inproc" and not 1 <= int(parse_host_port(location)[1]) <= 65535:
            raise ValueError("the port is not in 1 to 65535")
    except ValueError as exc:
        raise ConfigError(f"--scheduler {address}: {exc}; expected a Dask scheduler's "
                          "address, for example tcp://10.0.0.5:8786") from None

"""``bench replay DIR``: re-run a recorded run's processing from its raw data alone
(bench/replay.py), and write a new result.json."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path as FsPath

from bench.commands.arg_types import path_name


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("replay", help="re-run the processing of a recorded run",
                       description="Re-run the processing of a recorded run from its raw "
                                   "data and config.toml alone, and write a new result.json "
                                   "(into a new or empty directory). Exit 0 when the "
                                   "processing gave its figures, whatever way the run "
                                   "ended (the status says); 2 when DIR is not a "
                                   "recording; 4 when its IMU data is shorter or more "
                                   "damaged than the run's result says (status failed); "
                                   "3 when stopped by SIGINT/SIGTERM (status aborted); "
                                   "else the code of what stopped it, with result.json "
                                   "saying why.")
    p.add_argument("dir", metavar="DIR", help="output directory of a `bench run`")
    p.add_argument("--out", type=path_name, metavar="DIR2",
                   help="where to write (default DIR/replay)")
    p.set_defaults(func=handle)


def handle(args: argparse.Namespace) -> int:
    run_dir = FsPath(args.dir)
    out_dir = FsPath(args.out) if args.out else run_dir / "replay"
    from bench.replay import replay

    code, result = replay(run_dir, out_dir)
    print(f"bench: replayed {result['imu']['samples']} samples of {result['procedure']} "
          f"({result['status']}{': ' + result['reason'] if result['reason'] else ''}); "
          f"result in {out_dir}/result.json", file=sys.stdout if code == 0 else sys.stderr)
    return code

"""``bench procedures``: list the procedures, their paths and durations."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("procedures", help="list the procedures and their path durations",
                       description="List every procedure with its rotation path's duration "
                                   "and number of moves (default configuration).")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=handle)


def listing() -> list[dict]:
    """One entry per procedure: name, description, duration_s, moves, phases."""
    from bench.settings import load_config
    from procedures.registry import PROCEDURES, available

    cfg = load_config()
    mods = available()
    out = []
    for name in PROCEDURES:
        module = mods[name]
        entry: dict = {"name": name, "description": getattr(module, "DESCRIPTION", "")}
        path = module.build_path(cfg)
        entry["duration_s"] = float(path.duration_s)
        entry["moves"] = len(path.steps)
        entry["phases"] = [{"start_s": a, "end_s": b, "name": n} for a, b, n in path.phases]
        out.append(entry)
    return out


def handle(args: argparse.Namespace) -> int:
    entries = listing()
    if args.json:
        import json

        print(json.dumps(entries, indent=2))
        return 0
    for e in entries:
        print(f"{e['name']:<20} {e['duration_s']:>8.1f} s  {e['moves']:>3} moves  "
              f"{e['description']}")
    return 0

"""``bench procedures``: list the procedures, their paths and durations.

Building the listing validates the default settings and builds every path, which takes
longer than the listing is worth, so it is kept like a ``.pyc``: a JSON file in
``procedures/__pycache__`` holding the entries and a digest of every project source file
the build imported and every shipped path and scenario file. The cached entries are used
only while that digest still matches; any change to those files rebuilds them.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
from importlib.util import find_spec
from pathlib import Path as FsPath

CACHE_FORMAT = 1
_PROJECT = ("bench", "procedures", "drivers")
_DATA_DIRS = (("procedures", "paths"), ("bench", "settings", "scenarios"))


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("procedures", help="list the procedures and their path durations",
                       description="List every procedure with its rotation path's duration "
                                   "and number of moves (default configuration).")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=handle)


def build_listing() -> list[dict]:
    """One entry per procedure: name, description, duration_s, moves, phases (built from
    the default configuration)."""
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


def _root() -> FsPath:
    """The directory holding the project's packages."""
    spec = find_spec("procedures")
    assert spec is not None and spec.submodule_search_locations is not None
    return FsPath(next(iter(spec.submodule_search_locations))).parent


def cache_file() -> FsPath:
    return _root() / "procedures" / "__pycache__" / "listing.json"


def _digest(root: FsPath, sources: list[str]) -> str:
    """Digest of the given source files and of every shipped data file (a file added
    to or removed from a data folder changes it too)."""
    data = [str(p.relative_to(root)) for parts in _DATA_DIRS
            for p in sorted(root.joinpath(*parts).glob("*.toml"))]
    h = hashlib.blake2b(sys.version.encode(), digest_size=20)
    for rel in [*sources, *data]:
        h.update(rel.encode() + b"\0")
        try:
            h.update((root / rel).read_bytes())
        except OSError:
            h.update(b"\0missing")
    return h.hexdigest()


def _imported_sources(root: FsPath) -> list[str]:
    out = set()
    for name, module in list(sys.modules.items()):
        file = getattr(module, "__file__", None)
        if name.split(".")[0] in _PROJECT and file:
            try:
                out.add(str(FsPath(file).resolve().relative_to(root.resolve())))
            except ValueError:
                continue
    return sorted(out)


def _cached(root: FsPath) -> list[dict] | None:
    try:
        doc = json.loads(cache_file().read_text(encoding="utf-8"))
        if doc.get("format") != CACHE_FORMAT or doc.get("python") != sys.version:
            return None
        if doc["digest"] != _digest(root, list(doc["sources"])):
            return None
        return list(doc["entries"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _store(root: FsPath, entries: list[dict]) -> None:
    """Write the cache atomically; a folder that cannot be written is skipped."""
    sources = _imported_sources(root)
    doc = {"format": CACHE_FORMAT, "python": sys.version, "sources": sources,
           "digest": _digest(root, sources), "entries": entries}
    file = cache_file()
    tmp = file.with_name(f"{file.name}.{os.getpid()}.tmp")
    try:
        file.parent.mkdir(exist_ok=True)
        tmp.write_text(json.dumps(doc), encoding="utf-8")
        os.replace(tmp, file)
    except OSError:
        tmp.unlink(missing_ok=True)


def listing() -> list[dict]:
    """The listing of ``build_listing``, from the cache while it is current."""
    root = _root()
    entries = _cached(root)
    if entries is None:
        entries = build_listing()
        _store(root, entries)
    return entries


def handle(args: argparse.Namespace) -> int:
    entries = listing()
    if args.json:
        print(json.dumps(entries, indent=2))
        return 0
    for e in entries:
        print(f"{e['name']:<20} {e['duration_s']:>8.1f} s  {e['moves']:>3} moves  "
              f"{e['description']}")
    return 0

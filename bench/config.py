"""The bench configuration (cli.md): the schema and loader of :mod:`bench.settings`.

``load_config`` resolves defaults, scenario, file and ``--set`` into a :class:`Config`:
the nested dict written as ``config.toml`` with the typed ``Settings`` beside it.
"""

from __future__ import annotations

from bench.settings import (
    Config,
    Settings,
    dumps,
    load_config,
    load_recorded,
    load_scenario,
    of,
    parse_set,
    read_toml,
    resolve,
    write_config,
)

__all__ = ["Config", "Settings", "axis_travel", "dumps", "load_config", "load_recorded",
           "load_scenario", "of", "parse_set", "read_toml", "resolve", "write_config"]


def axis_travel(cfg: Config | dict, axis_name: str) -> tuple[float, float] | None:
    """(lo, hi) of the ``inner`` or ``outer`` axis' stops, or None."""
    return of(cfg).table.travel(axis_name)

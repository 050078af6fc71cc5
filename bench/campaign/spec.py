"""A campaign spec (TOML) and the cases it expands to.

    procedure = "compare"
    seeds = { first = 1, count = 50 }   # distinct = true: each grid point its own seeds
    keep_raw = false            # true: keep each case's full run directory
    worker_memory_mb = 2048     # a worker past this after a case is restarted (fresh process)
    [set]                       # applied to every case, as --set would
    "sim.scenario" = "lab"
    [grid]                      # lists; one case per combination and seed
    "site.latitude_deg" = [0.0, 30.0, 60.0]

A case is one combination of the grid's values and one seed. Every case is resolved
through the configuration loader (the same checks as ``bench run --set``) before any
runs, so a bad key or value stops the campaign with exit 2, naming the case and the key.
"""

from __future__ import annotations

import itertools
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path as FsPath
from typing import Any

from bench.errors import BenchError, ConfigError

try:
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

TOP_KEYS = ("procedure", "seeds", "set", "grid", "keep_raw", "worker_memory_mb")
DEFAULT_TRANSPORT = "direct"  # campaigns run in-process unless the spec says "wire"
# a run leaves a few MB of native memory behind in its process (the Rerun recording stream,
# the Agg renderer's heap), so a worker is replaced by a fresh one past this size
DEFAULT_WORKER_MEMORY_MB = 2048
# every case is validated before the first runs (about a millisecond each) and is a row
# of cases.parquet: beyond this a campaign is better split (its days of CPU too)
MAX_CASES = 100_000


@dataclass(frozen=True)
class Case:
    """One run of a campaign: its id, seed and the overrides it runs with."""

    case_id: str
    seed: int
    overrides: dict[str, Any]  # every [set] and [grid] key of this case, as given

    def sets(self) -> list[str]:
        """The overrides as ``--set KEY=VALUE`` strings (TOML value syntax)."""
        from bench.settings.load import toml_value

        out = []
        for k, v in self.overrides.items():
            try:
                out.append(f"{k}={toml_value(v, finite=False)}")
            except TypeError:
                raise ConfigError(f"cannot express {v!r} as a config value") from None
        return out


@dataclass
class Spec:
    procedure: str
    seed_first: int
    seed_count: int
    fixed: dict[str, Any] = field(default_factory=dict)
    grid: dict[str, list] = field(default_factory=dict)
    keep_raw: bool = False
    source: str = ""
    worker_memory_mb: int = DEFAULT_WORKER_MEMORY_MB
    distinct_seeds: bool = False  # each grid point its own block of seeds

    def identity(self) -> dict[str, Any]:
        """What the cases and their results depend on, resolved (the default transport
        included) and as JSON holds it: a campaign directory belongs to one identity,
        recorded in its campaign.json. ``worker_memory_mb`` is left out: it only says when
        a worker is replaced, so a resumed campaign may change it."""
        return json_plain({"procedure": self.procedure,
                           "seeds": {"first": self.seed_first, "count": self.seed_count,
                                     "distinct": self.distinct_seeds},
                           "set": self.fixed, "grid": self.grid,
                           "keep_raw": self.keep_raw})

    def cases(self) -> list[Case]:
        """The cartesian product of the grid's values, times the seeds, in a fixed order."""
        axes = list(self.grid)
        names = _short_names(axes)
        out = []
        for rank, combo in enumerate(itertools.product(*(self.grid[a] for a in axes))):
            point = dict(zip(axes, combo))
            first = self.seed_first + (rank * self.seed_count if self.distinct_seeds else 0)
            for seed in range(first, first + self.seed_count):
                parts = [f"{names[a]}-{_slug(v)}" for a, v in point.items()]
                parts.append(f"seed-{seed:04d}")
                out.append(Case("_".join(parts), seed, {**self.fixed, **point}))
        return out


def json_plain(data: Any) -> Any:
    """``data`` as it reads back from JSON (tuples as lists, other values as text), so a
    spec or a case's overrides compare equal to their recorded copies."""
    return json.loads(json.dumps(data, sort_keys=True, default=str))


def identity_changes(here: dict, there: dict, here_name: str = "here",
                     there_name: str = "there") -> list[str]:
    """The keys where two spec identities differ (``[set] "sim.scenario"``, ``seeds.count``
    and the like), each with its value in both, ``absent`` where one has no such key."""
    def flat(d: dict) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for k, v in d.items():
            if k in ("seeds", "set", "grid") and isinstance(v, dict):
                for kk, vv in v.items():
                    out[f"seeds.{kk}" if k == "seeds" else f'[{k}] "{kk}"'] = vv
            else:
                out[k] = v
        return out

    a, b = flat(here), flat(there)
    missing = object()
    diffs = []
    for key in dict.fromkeys([*a, *b]):
        x, y = a.get(key, missing), b.get(key, missing)
        if x != y:
            show = lambda v: "absent" if v is missing else json.dumps(v)
            diffs.append(f"{key}: {show(x)} in {here_name}, {show(y)} in {there_name}")
    return diffs


def _slug(v: Any) -> str:
    text = f"{v:g}" if isinstance(v, float) else str(v)
    return re.sub(r"[^A-Za-z0-9.+-]+", "", text.replace(" ", "")) or "x"


def _short_names(axes: list[str]) -> dict[str, str]:
    """Each grid key by its last part (``latitude_deg``), or whole where that is ambiguous."""
    leaf = {a: a.rsplit(".", 1)[-1] for a in axes}
    return {a: leaf[a] if list(leaf.values()).count(leaf[a]) == 1 else a for a in axes}


def load_spec(path: str | FsPath) -> Spec:
    """Read and check the spec's own keys (not yet the cases: see :func:`validate`)."""
    from bench.run_record import check_config_file

    p = FsPath(path)
    # missing, a directory, an unreadable, binary or non-UTF-8 file: one line, as --config
    check_config_file(p, what="campaign spec")
    try:
        raw = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:  # removed in between
        raise ConfigError(f"campaign spec {p} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"campaign spec {p}: not valid TOML ({exc})") from None
    return parse_spec(raw, str(p))


def parse_spec(raw: dict, origin: str = "campaign spec") -> Spec:
    for k in raw:
        if k not in TOP_KEYS:
            raise ConfigError(f"{origin}: unknown key {k!r}: expected "
                              + ", ".join(TOP_KEYS))
    proc = raw.get("procedure")
    if not isinstance(proc, str):
        raise ConfigError(f"{origin}: key procedure: expected a procedure name, "
                          f"for example \"self-calibration\"")
    seeds = raw.get("seeds", {"first": 1, "count": 1})
    if not isinstance(seeds, dict) or set(seeds) - {"first", "count", "distinct"}:
        raise ConfigError(f"{origin}: key seeds: expected {{ first = N, count = M }} "
                          "(and distinct = true for each grid point its own seeds)")
    distinct = seeds.get("distinct", False)
    if not isinstance(distinct, bool):
        raise ConfigError(f"{origin}: key seeds.distinct: expected true or false")
    first, count = seeds.get("first", 1), seeds.get("count", 1)
    for name, v, lo in (("first", first, 0), ("count", count, 1)):
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            raise ConfigError(f"{origin}: key seeds.{name}: expected an integer >= {lo}, "
                              f"got {v!r}")
    fixed = raw.get("set", {})
    grid = raw.get("grid", {})
    for name, table in (("set", fixed), ("grid", grid)):
        if not isinstance(table, dict):
            raise ConfigError(f"{origin}: [{name}]: expected a table of "
                              "\"section.key\" = value")
        for k in table:
            if "." not in k:
                raise ConfigError(f"{origin}: [{name}] key {k!r}: expected "
                                  "\"section.key\", for example \"sim.scenario\"")
    for k, values in grid.items():
        if not isinstance(values, list) or not values:
            raise ConfigError(f"{origin}: [grid] key {k!r}: expected a non-empty list of "
                              f"values, got {values!r}")
        if k in fixed:
            raise ConfigError(f"{origin}: key {k!r} is in both [set] and [grid]")
    for k in ("sim.seed",):
        if k in fixed or k in grid:
            raise ConfigError(f"{origin}: key {k!r}: the seeds come from seeds = "
                              "{ first, count }")
    keep_raw = raw.get("keep_raw", False)
    if not isinstance(keep_raw, bool):
        raise ConfigError(f"{origin}: key keep_raw: expected true or false")
    memory = raw.get("worker_memory_mb", DEFAULT_WORKER_MEMORY_MB)
    if isinstance(memory, bool) or not isinstance(memory, int) or memory < 1:
        raise ConfigError(f"{origin}: key worker_memory_mb: expected an integer >= 1 "
                          f"(MB), got {memory!r}")
    cases = count * math.prod(len(v) for v in grid.values())
    if cases > MAX_CASES:
        raise ConfigError(f"{origin}: {cases} cases (seeds.count x the grid's points): "
                          f"expected at most {MAX_CASES}; split the campaign")
    fixed = {"sim.transport": DEFAULT_TRANSPORT, **fixed}
    return Spec(proc, first, count, fixed, dict(grid), keep_raw, origin, memory, distinct)


def validate(spec: Spec) -> list[Case]:
    """Every case resolved as its run would resolve it, and its path checked against the
    table limits; the first bad case raises ConfigError naming it and the key."""
    from bench import settings
    from bench.table_limits import path_limits
    from procedures import registry

    try:
        module = registry.get(spec.procedure)
    except ConfigError as exc:
        raise ConfigError(f"{spec.source}: key procedure: {exc}") from None
    cases = spec.cases()
    ids = [c.case_id for c in cases]
    if len(set(ids)) != len(ids):
        dup = next(i for i in ids if ids.count(i) > 1)
        raise ConfigError(f"{spec.source}: two cases share the id {dup!r}: make the grid's "
                          "values distinct")
    checked: dict[str, str] = {}
    for case in cases:
        # seeds do not change what is valid: check each grid point once, then each seed
        point = json.dumps(case.overrides, sort_keys=True, default=str)
        try:
            cfg = settings.load_config(None, case.sets(), seed=case.seed, sim=True)
            if point not in checked:
                module.build_path(cfg).check(path_limits(cfg))
                checked[point] = case.case_id
        except BenchError as exc:
            raise ConfigError(f"{spec.source}: case {case.case_id}: {exc}") from None
        except ValueError as exc:
            raise ConfigError(f"{spec.source}: case {case.case_id}: procedure "
                              f"{spec.procedure}: {exc}") from None
    return cases

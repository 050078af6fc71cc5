"""Rotation paths as TOML files (docs/path-files.md): read, write, and the built-in ones.

A path file lists steps in order. A step is a move of one axis (``move_by`` or
``move_to`` degrees at ``rate_deg_s`` and ``accel_deg_s2``) or a rest (``dwell_s``). A move
starts when the step before it ends, or at its own ``at_s`` when it gives one (later
than that end; the gap is a rest). ``phases`` name spans of the path: self-calibration
reads where its calibration part ends from the phase ``calibration``.

The built-in paths ship as files in ``procedures/paths/``; a procedure runs its path
from ``procedure.<name>.path_file`` when that key is set, from its shipped file when
all of its path settings have their defaults, and from its generator otherwise.
"""

from __future__ import annotations

import json
import math
import shutil
from importlib import resources
from pathlib import Path as FsPath
from typing import Any

from bench.errors import ConfigError
from bench.nav.trapezoid import move_duration_s
from bench.path import Path, Step
from bench.table_limits import (
    MAX_ACCEL_DEG_S2,
    MAX_ANGLE_DEG,
    MAX_PATH_S,
    MAX_RATE_DEG_S,
    MIN_ACCEL_DEG_S2,
    MIN_RATE_DEG_S,
)
from drivers.table.base import Axis, AxisLimits

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

FORMAT_VERSION = 1
AXIS_NAMES = {"inner": Axis.INNER, "outer": Axis.OUTER}
_AXIS_LABEL = {Axis.INNER: "inner", Axis.OUTER: "outer"}
_MOVE_KEYS = {"axis", "move_by", "move_to", "rate_deg_s", "accel_deg_s2", "at_s"}
_TOP_KEYS = {"format_version", "name", "description", "duration_s", "phases", "steps"}
BUILTIN_PACKAGE = "procedures.paths"
_COMMANDABLE = "the least the table's 6-decimal commands carry, to the largest table limit"


class PathFile:
    """A loaded path file: the Path (its ``origin``: this file and the file step of each
    move), its description and where it was read."""

    def __init__(self, path: Path, description: str, source: str) -> None:
        self.path = path
        self.description = description
        self.source = source

    @property
    def move_steps(self) -> list[int]:
        """The file step number (from 1) of each of the path's moves."""
        return self.path.origin[1] if self.path.origin is not None else []

    def check(self, limits: dict[Axis, AxisLimits]) -> None:
        """Path.check: its errors name the file and the file's step number."""
        self.path.check(limits)


def _shown(x: float) -> str:
    """A value as a message writes it: short (``:g``) where that is exact, else with the
    digits that tell it from a bound it passes (2000000.5, not 2e+06)."""
    return f"{x:g}" if float(f"{x:g}") == x else f"{x:.12g}"


def _number(where: str, key: str, value: Any, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value):
        raise ConfigError(f"{where}: {key} = {value!r}, expected a number")
    if positive and value <= 0:
        raise ConfigError(f"{where}: {key} = {value!r}, expected a number > 0")
    return float(value)


def _within(where: str, key: str, value: float, lo: float, hi: float, unit: str,
            why: str = "") -> float:
    """``value`` when lo <= value <= hi, else ConfigError naming the range (exit 2)."""
    if not lo <= value <= hi:
        raise ConfigError(f"{where}: {key} = {_shown(value)}, expected {lo:g} to {hi:g} {unit}"
                          + (f" ({why})" if why else ""))
    return value


def _ends_in_time(where: str, what: str, t_s: float) -> float:
    """``t_s``, the time a step ends, when within MAX_PATH_S, else ConfigError (exit 2)."""
    if not t_s <= MAX_PATH_S:
        raise ConfigError(f"{where}: {what} ends at {_shown(t_s)} s, expected the path to end "
                          f"within {MAX_PATH_S:g} s (the longest path the bench runs)")
    return t_s


def _axis(where: str, value: Any) -> Axis:
    if isinstance(value, str) and value.lower() in AXIS_NAMES:
        return AXIS_NAMES[value.lower()]
    if isinstance(value, int) and not isinstance(value, bool) and value in (1, 2):
        return Axis(value)
    raise ConfigError(f"{where}: axis = {value!r}, expected \"inner\" or \"outer\"")


def _require(doc: dict, source: str, key: str, expected: str) -> None:
    """A top-level key the file must give: its absence named as such (exit 2)."""
    if key not in doc:
        empty = "the file is empty: " if not doc else ""
        raise ConfigError(f"{source}: {empty}missing key {key} (expected {expected})")


def from_dict(doc: dict, source: str = "path file") -> PathFile:
    """The PathFile of a parsed document; ConfigError (exit 2) naming what is wrong."""
    _require(doc, source, "format_version", f"{FORMAT_VERSION}")
    if doc["format_version"] != FORMAT_VERSION:
        raise ConfigError(f"{source}: format_version = {doc['format_version']!r}, "
                          f"expected {FORMAT_VERSION}")
    unknown = sorted(set(doc) - _TOP_KEYS)
    if unknown:
        raise ConfigError(f"{source}: unknown key(s) {unknown}, expected some of "
                          f"{sorted(_TOP_KEYS)}")
    _require(doc, source, "name", "a non-empty string")
    name = doc["name"]
    if not isinstance(name, str) or not name:
        raise ConfigError(f"{source}: name = {name!r}, expected a non-empty string")
    description = doc.get("description", "")
    if not isinstance(description, str):
        raise ConfigError(f"{source}: description = {description!r}, expected a string")
    _require(doc, source, "steps", "a list of steps")
    raw_steps = doc["steps"]
    if not isinstance(raw_steps, list) or not raw_steps:
        raise ConfigError(f"{source}: steps = {raw_steps!r}, expected a list of steps")
    steps: list[Step] = []
    move_steps: list[int] = []
    position = {Axis.INNER: 0.0, Axis.OUTER: 0.0}
    t = 0.0
    for n, st in enumerate(raw_steps, start=1):
        where = f"{source} step {n}"
        if not isinstance(st, dict):
            raise ConfigError(f"{where}: {st!r}, expected a table")
        if "dwell_s" in st:
            if set(st) != {"dwell_s"}:
                raise ConfigError(f"{where}: a dwell takes dwell_s alone, got keys "
                                  f"{sorted(st)}")
            dwell = _number(where, "dwell_s", st["dwell_s"])
            if dwell < 0:
                raise ConfigError(f"{where}: dwell_s = {_shown(dwell)}, expected >= 0")
            t = _ends_in_time(where, f"the dwell of {_shown(dwell)} s", t + dwell)
            continue
        bad = sorted(set(st) - _MOVE_KEYS)
        if bad:
            raise ConfigError(f"{where}: unknown key(s) {bad}, expected dwell_s or some of "
                              f"{sorted(_MOVE_KEYS)}")
        if ("move_by" in st) == ("move_to" in st):
            raise ConfigError(f"{where}: expected exactly one of move_by, move_to "
                              "(degrees), or dwell_s")
        for key in ("axis", "rate_deg_s", "accel_deg_s2"):
            if key not in st:
                raise ConfigError(f"{where}: missing {key}")
        axis = _axis(where, st["axis"])
        command = "move_by" if "move_by" in st else "move_to"
        value = _within(where, command, _number(where, command, st[command]),
                        -MAX_ANGLE_DEG, MAX_ANGLE_DEG, "deg",
                        "the most an axis turns in the longest path the bench runs")
        rate = _within(where, "rate_deg_s", _number(where, "rate_deg_s", st["rate_deg_s"]),
                       MIN_RATE_DEG_S, MAX_RATE_DEG_S, "deg/s", _COMMANDABLE)
        accel = _within(where, "accel_deg_s2",
                        _number(where, "accel_deg_s2", st["accel_deg_s2"]),
                        MIN_ACCEL_DEG_S2, MAX_ACCEL_DEG_S2, "deg/s^2", _COMMANDABLE)
        start = t
        if "at_s" in st:
            start = _number(where, "at_s", st["at_s"])
            if start < t - 1e-9:
                raise ConfigError(f"{where}: at_s = {_shown(start)} is before the previous step "
                                  f"ends at {_shown(t)} s")
        step = Step(start, axis, command, value, rate, accel)
        distance = value if command == "move_by" else value - position[axis]
        if distance == 0:
            raise ConfigError(f"{where}: {command} = {_shown(value)} turns the {_AXIS_LABEL[axis]} "
                              f"axis by 0 deg, expected a move of non-zero degrees (a rest "
                              "is a dwell_s step)")
        position[axis] += distance
        t = _ends_in_time(where, f"the move of {_shown(distance)} deg at {rate:g} deg/s",
                          start + move_duration_s(distance, rate, accel))
        steps.append(step)
        move_steps.append(n)
    duration = t
    if "duration_s" in doc:
        duration = _within(source, "duration_s", _number(source, "duration_s",
                                                         doc["duration_s"], positive=True),
                           0.0, MAX_PATH_S, "s")
        if duration < t - 1e-9:
            raise ConfigError(f"{source}: duration_s = {_shown(duration)}, but the steps end at "
                              f"{_shown(t)} s")
    elif duration <= 0:
        raise ConfigError(f"{source}: the steps end at 0 s, expected a path of positive "
                          "duration (a move or a dwell_s > 0)")
    phases = []
    for k, ph in enumerate(doc.get("phases") or [], start=1):
        where = f"{source} phase {k}"
        if not isinstance(ph, dict) or set(ph) != {"name", "start_s", "end_s"}:
            raise ConfigError(f"{where}: {ph!r}, expected a table of name, start_s, end_s")
        a, b = _number(where, "start_s", ph["start_s"]), _number(where, "end_s", ph["end_s"])
        if not (isinstance(ph["name"], str) and 0 <= a < b <= duration + 1e-9):
            raise ConfigError(f"{where}: expected a name and 0 <= start_s < end_s <= "
                              f"{_shown(duration)} (the path's duration), got {ph!r}")
        phases.append((a, b, ph["name"]))
    path = Path(name, duration, steps, phases, origin=(source, move_steps))
    return PathFile(path, description, source)


def load(file: str | FsPath) -> PathFile:
    """Read a path file; ConfigError (exit 2) naming the file when unreadable or invalid."""
    from bench.run_record import check_config_file

    f = FsPath(file)
    # missing, a directory, an unreadable, binary or non-UTF-8 file: one line, as --config
    check_config_file(f, what="path file")
    try:
        doc = tomllib.loads(f.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"path file {f}: cannot read it: {exc.strerror or exc}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"path file {f}: not valid TOML: {exc}") from None
    return from_dict(doc, f"path file {f}")


def _num(x: float) -> str:
    return repr(float(x))


def dumps(path: Path, description: str = "") -> str:
    """The path as a TOML path file. Every move carries its ``at_s``, so the file reads
    back to exactly the same Path (floats are written in their shortest exact form)."""
    lines = [f"# rotation path {path.name!r} (format: docs/path-files.md)",
             f"format_version = {FORMAT_VERSION}", f"name = {json.dumps(path.name)}",
             f"description = {json.dumps(description)}",
             f"duration_s = {_num(path.duration_s)}", "phases = ["]
    for a, b, name in path.phases:
        lines.append(f"  {{ name = {json.dumps(name)}, start_s = {_num(a)}, "
                     f"end_s = {_num(b)} }},")
    lines += ["]", "steps = ["]
    for s in sorted(path.steps, key=lambda x: x.at_s):
        lines.append(f"  {{ at_s = {_num(s.at_s)}, axis = \"{_AXIS_LABEL[s.axis]}\", "
                     f"{s.command} = {_num(s.value_deg)}, rate_deg_s = "
                     f"{_num(s.max_rate_deg_s)}, accel_deg_s2 = {_num(s.max_accel_deg_s2)} }},")
    lines.append("]")
    return "\n".join(lines) + "\n"


def write(path: Path, file: str | FsPath, description: str = "",
          exclusive: bool = False) -> None:
    """Write the path file (``exclusive``: only as a new file); ConfigError (exit 2)
    naming the file when it cannot be written."""
    f = FsPath(file)
    try:
        with open(f, "x" if exclusive else "w", encoding="utf-8") as out:
            out.write(dumps(path, description))
    except FileExistsError:
        raise ConfigError(f"path file {f}: exists already (it is not overwritten); "
                          f"expected a new file") from None
    except OSError as exc:
        raise ConfigError(f"path file {f}: cannot write it: {exc.strerror or exc}") from None


def builtin(file_name: str) -> PathFile:
    """A path file shipped in the package (procedures/paths/<file_name>)."""
    res = resources.files(BUILTIN_PACKAGE).joinpath(file_name)
    doc = tomllib.loads(res.read_text(encoding="utf-8"))
    return from_dict(doc, f"built-in path {file_name}")


def section(cfg: Any, name: str) -> dict:
    """The validated ``[procedure.<name>]`` of cfg as a dict (bench.settings)."""
    from bench.settings import of

    return of(cfg).procedure_settings(name).model_dump()


def differs(value: Any, default: Any) -> bool:
    """A setting changed from its default (numbers compared as floats)."""
    try:
        return float(value) != float(default)
    except (TypeError, ValueError):
        return value != default


def path_for(cfg: Any, name: str, builtin_file: str, generator,
             path_defaults: dict[str, Any]) -> Path:
    """The path a procedure runs: ``procedure.<name>.path_file``; else the shipped file
    when every path setting (``path_defaults``: key -> default) has its default; else
    ``generator(cfg)``."""
    given = section(cfg, name)
    file = given.get("path_file") or ""
    changed = sorted(k for k, v in path_defaults.items()
                     if k in given and differs(given[k], v))
    if file:
        if changed:
            raise ConfigError(f"procedure.{name}.path_file is set: the path settings "
                              f"{changed} do not apply to a path file; remove them")
        return load(file).path
    if changed:
        return generator(cfg)
    return builtin(builtin_file).path


RECORDED_FILE = "path_file.toml"


def _given_file(cfg: Any, name: str) -> str:
    try:
        return str(section(cfg, name).get("path_file") or "")
    except KeyError:  # not a procedure with settings
        return ""


def keep_copy(cfg: Any, name: str, run_dir: FsPath) -> None:
    """Copy the run's ``procedure.<name>.path_file`` into its run directory as
    ``path_file.toml``, so the run replays after the file moves or changes."""
    file = _given_file(cfg, name)
    if file and FsPath(file).is_file():
        shutil.copyfile(file, FsPath(run_dir) / RECORDED_FILE)


def recorded(cfg: Any, name: str, run_dir: FsPath) -> Any:
    """The recorded config with ``path_file`` pointing at the run directory's copy (the
    file the run ran), when the run had a path file and kept its copy."""
    from bench.settings import Config, Settings, of

    copy = FsPath(run_dir) / RECORDED_FILE
    if not _given_file(cfg, name) or not copy.is_file():
        return cfg
    data = of(cfg).model_dump(by_alias=True, exclude_none=True)
    data["procedure"][name]["path_file"] = str(copy)
    return Config.of_settings(Settings.model_validate(data))


PATH_FILE_SETTING = ("", None, "rotation path from a TOML path file (docs/path-files.md); "
                     "empty: the built-in path")


def repeat(cycle: Path, start_s: float, duration_s: float) -> list[Step]:
    """The cycle's moves played again and again from ``start_s``, each repetition
    ``cycle.duration_s`` after the last; only moves that end by ``start_s + duration_s``."""
    out: list[Step] = []
    position = {Axis.INNER: 0.0, Axis.OUTER: 0.0}
    end_s = start_s + duration_s + 1e-9
    moves = sorted(cycle.steps, key=lambda x: x.at_s)
    offset = start_s
    while moves:
        for st in moves:
            at = offset + st.at_s
            if at + st.duration_s(position[st.axis]) > end_s:
                return out
            out.append(Step(at, st.axis, st.command, st.value_deg, st.max_rate_deg_s,
                            st.max_accel_deg_s2))
            position[st.axis] = st.value_deg if st.command == "move_to" \
                else position[st.axis] + st.value_deg
        offset += cycle.duration_s
    return out

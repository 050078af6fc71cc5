"""A pydantic ValidationError as one line naming the key, what it allows, and a hint."""

from __future__ import annotations

import typing
from typing import Any

from pydantic import BaseModel, ValidationError
from pydantic.fields import FieldInfo

from bench.errors import ConfigError
from bench.settings._schema import bounds, components, range_end, subsection, unwrap
from bench.settings._types import suggest
from bench.settings.procedures import RENAMED

_TYPES = {"int_type": "an integer", "int_parsing": "an integer", "float_type": "a number",
          "float_parsing": "a number", "finite_number": "a finite number",
          "string_type": "a string", "bool_type": "true or false",
          "list_type": "a list of numbers", "model_type": "a table", "dict_type": "a table",
          "model_attributes_type": "a table"}
_CUSTOM = ("component", "components", "travel", "even", "auto", "dir", "band", "nyquist",
           "coarse", "rate", "drills")


def _walk(root: type[BaseModel], loc: tuple) -> tuple[str, Any, list, list[str]]:
    """Along ``loc``: (qualified name, annotation, metadata, sibling names of the last)."""
    ann: Any = root
    meta: list = []
    names: list[str] = []
    siblings: list[str] = []
    for part in loc:
        bare, outer = unwrap(ann)
        if isinstance(part, int):
            comps = components([*meta, *outer])
            if comps is not None and part < len(comps.names):
                names.append(comps.names[part])
            else:
                names[-1] += f"[{part}]"
            args = typing.get_args(bare)
            ann, meta = (args[0] if args else Any), []
            continue
        names.append(str(part))
        if not (isinstance(bare, type) and issubclass(bare, BaseModel)):
            return ".".join(names), Any, [], []
        fields = {(info.alias or f): info for f, info in bare.model_fields.items()}
        siblings = list(fields)
        info: FieldInfo | None = fields.get(part)
        if info is None:
            return ".".join(names), None, [], siblings
        ann, meta = info.annotation, list(info.metadata)
    return ".".join(names), ann, meta, siblings


def _bounds(ann: Any, meta: list) -> str:
    _, more = unwrap(ann)
    b = bounds([*meta, *more])
    lo = "" if b.lo is None else f"more than {range_end(b.lo)}" if b.lo_strict else range_end(b.lo)
    hi = "" if b.hi is None else f"less than {range_end(b.hi)}" if b.hi_strict else range_end(b.hi)
    if lo and hi:
        return f"{lo} to {hi}" if not b.lo_strict else f"{lo} and at most {hi}"
    return lo and f"at least {lo}" or hi and f"at most {hi}"


def _shown(value: Any) -> str:
    """A value as the message quotes it: an integer too long to read (1e308 given for
    an integer key) in float notation."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10**15:
        return f"{float(value):g}"
    return repr(value)


def _all_names(root: type[BaseModel], prefix: str = "") -> tuple[list[str], list[str]]:
    """(qualified section names, qualified key names) of the schema."""
    sections, keys = [], []
    for f, info in root.model_fields.items():
        name = f"{prefix}{info.alias or f}"
        bare = subsection(info.annotation)
        if bare is not None:
            sections.append(name)
            s, k = _all_names(bare, name + ".")
            sections += s
            keys += k
        else:
            keys.append(name)
    return sections, keys


def _containing(leaf: str, siblings: list[str]) -> str:
    hits = [s for s in siblings if leaf in s]
    return f"; did you mean {hits[0]!r}?" if len(hits) == 1 else ""


def one_line(exc: ValidationError, root: type[BaseModel], origin: str) -> ConfigError:
    """The first error of ``exc`` as a ConfigError (exit 2) of one line."""
    err = exc.errors()[0]
    loc, kind, value = tuple(err["loc"]), err["type"], err.get("input")
    where = f"{origin}: " if origin else ""
    qualified, ann, meta, siblings = _walk(root, loc)
    if kind == "extra_forbidden":
        sections, keys = _all_names(root)
        leaf = str(loc[-1])
        if len(loc) == 1 and not isinstance(value, dict):
            return ConfigError(f"{where}key {leaf!r} is outside any section; expected one "
                               f"of [{'], ['.join(siblings)}]")
        if isinstance(value, dict) and len(loc) <= 2 and qualified not in keys:
            return ConfigError(f"{where}unknown config section [{qualified}]"
                               + suggest(qualified, sections))
        hint = f"; did you mean {RENAMED[leaf]!r}?" if RENAMED.get(leaf) in siblings \
            else suggest(leaf, siblings) or _containing(leaf, siblings) \
            or suggest(qualified, keys, cutoff=0.8)
        return ConfigError(f"{where}unknown config key {qualified}{hint}")
    if origin.startswith("--set"):  # the key names itself; a file or scenario is named
        where = ""
    if kind in _CUSTOM:
        sep = "." if kind in ("component", "auto", "dir", "band", "coarse", "rate", "drills") \
            else ": "
        if not loc:
            return ConfigError(f"{where}{err['msg']}")
        return ConfigError(f"{where}config key {qualified}{sep}{err['msg']}")
    if kind in ("greater_than", "greater_than_equal", "less_than", "less_than_equal"):
        return ConfigError(f"{where}config key {qualified} = {_shown(value)} is out of "
                           f"range: expected {_bounds(ann, meta)}")
    if kind == "literal_error":
        choices = [str(a) for a in typing.get_args(unwrap(ann)[0])]
        return ConfigError(f"{where}config key {qualified} = {value!r}: expected one of "
                           + ", ".join(repr(c) for c in choices)
                           + (suggest(value, choices) if isinstance(value, str) else ""))
    if kind in ("too_short", "too_long"):
        return ConfigError(f"{where}config key {qualified}: expected "
                           f"{err.get('ctx', {}).get('max_length', '')} numbers, got "
                           f"{value!r}")
    expected = _TYPES.get(kind)
    if expected:
        return ConfigError(f"{where}config key {qualified}: expected {expected}, got "
                           f"{value!r}")
    return ConfigError(f"{where}config key {qualified}: {err['msg']}")

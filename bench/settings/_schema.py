"""Reading the settings schema back, for the one-line errors and the generated reference:
an annotation's bare type and metadata, a key's range, a vector's component names, and
whether a field is a sub-section."""

from __future__ import annotations

import types
import typing
from collections.abc import Iterable
from typing import Any, NamedTuple

from annotated_types import Ge, Gt, Le, Lt
from pydantic import BaseModel
from pydantic.fields import FieldInfo

from bench.settings._types import Components, Components3


def unwrap(ann: Any) -> tuple[Any, list]:
    """(bare type, metadata) of an annotation, through Annotated and Optional."""
    meta: list = []
    while True:
        if typing.get_origin(ann) is typing.Annotated:
            ann, *more = typing.get_args(ann)
            meta += more
            continue
        args = [a for a in typing.get_args(ann) if a is not type(None)]
        if typing.get_origin(ann) in (typing.Union, types.UnionType) and len(args) == 1:
            ann = args[0]
            continue
        return ann, meta


class Bounds(NamedTuple):
    """A key's range: each end None where open-ended, ``*_strict`` for > and <."""

    lo: float | None
    lo_strict: bool
    hi: float | None
    hi_strict: bool


def range_end(x: float) -> str:
    """A range's end as the messages and the reference write it: an integer in full
    (2**63 - 1, not 9.22337e+18), a float in its shortest form."""
    return str(x) if isinstance(x, int) and not isinstance(x, bool) else f"{x:g}"


def bounds(items: Iterable[Any]) -> Bounds:
    """The range that the ``Ge``/``Gt``/``Le``/``Lt`` constraints among ``items`` (field
    metadata, a ``FieldInfo``'s own metadata looked into) allow."""
    lo: Any = None
    hi: Any = None
    lo_strict = hi_strict = False
    for m in items:
        for c in (m.metadata if isinstance(m, FieldInfo) else [m]):
            if isinstance(c, Ge):
                lo, lo_strict = c.ge, False
            elif isinstance(c, Gt):
                lo, lo_strict = c.gt, True
            elif isinstance(c, Le):
                hi, hi_strict = c.le, False
            elif isinstance(c, Lt):
                hi, hi_strict = c.lt, True
    return Bounds(lo, lo_strict, hi, hi_strict)


def components(meta: Iterable[Any]) -> Components | None:
    """The component names a vector key's validator carries, or None."""
    return next((getattr(m, "func", None) for m in meta
                 if isinstance(getattr(m, "func", None), Components)), None)


def subsection(ann: Any) -> type[BaseModel] | None:
    """The section model a field holds (a table of keys, not a vector of them), or None."""
    bare, _ = unwrap(ann)
    if isinstance(bare, type) and issubclass(bare, BaseModel) and \
            not issubclass(bare, Components3):
        return bare
    return None

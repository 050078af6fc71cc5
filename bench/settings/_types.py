"""Building blocks of the settings schema: a section base, keys with a unit, vectors.

Every key is a pydantic field declared with :func:`key`: its default, its range
(``ge``/``le``/``gt``/``lt``), its unit and one line of help. Sections forbid unknown
keys, take numbers strictly (no ``"1"`` for 1, no ``true`` for 1, no nan or inf) and are
frozen: what was validated at load is what every reader sees.
"""

from __future__ import annotations

import difflib
from typing import Annotated, Any

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, model_validator
from pydantic_core import PydanticCustomError

VEC3 = ("x", "y", "z")


class Section(BaseModel):
    """A table of the config file: unknown keys refused, values strict and final."""

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, frozen=True,
                              populate_by_name=True, validate_default=False)

    @model_validator(mode="before")
    @classmethod
    def _integral_floats(cls, data: Any) -> Any:
        """An integer key takes 400.0 as 400 (but not 400.5, nor true)."""
        if not isinstance(data, dict):
            return data
        ints = {info.alias or f for f, info in cls.model_fields.items()
                if info.annotation is int}
        return {k: int(v) if k in ints and isinstance(v, float) and v.is_integer() else v
                for k, v in data.items()}


def key(default: Any, help: str, unit: str = "", *, ge: float | None = None,
        le: float | None = None, gt: float | None = None, lt: float | None = None,
        alias: str | None = None, note: str = "") -> Any:
    """One key: default, one line of help, unit, range. ``note`` is shown in the reference
    next to the range (for example the meaning of a sentinel value)."""
    extra: dict[str, Any] = {"unit": unit, "note": note}
    kwargs: dict[str, Any] = {"ge": ge, "le": le, "gt": gt, "lt": lt}
    kwargs = {k: v for k, v in kwargs.items() if v is not None}
    if isinstance(default, BaseModel | list | dict):
        value = default
        return Field(default_factory=lambda: value.model_copy() if isinstance(value, BaseModel)
                     else type(value)(value), description=help, alias=alias,
                     json_schema_extra=extra, **kwargs)
    return Field(default, description=help, alias=alias, json_schema_extra=extra, **kwargs)


def suggest(name: str, known: list[str] | tuple[str, ...], cutoff: float = 0.6) -> str:
    """``; did you mean 'x'?`` for the nearest known name, or nothing."""
    close = difflib.get_close_matches(name, list(known), n=1, cutoff=cutoff)
    return f"; did you mean {close[0]!r}?" if close else ""


class Components:
    """Marks a list whose items are named components (error messages, the reference)."""

    def __init__(self, names: tuple[str, ...]) -> None:
        self.names = names

    def __call__(self, value: Any) -> Any:
        """A table by component name becomes the list in order; missing ones are 0."""
        if isinstance(value, dict):
            for name in value:
                if name not in self.names:
                    raise PydanticCustomError(
                        "component", "{name}: unknown component, expected one of "
                        "{names}{hint}", {"name": name, "names": ", ".join(self.names),
                                          "hint": suggest(name, self.names)})
            return [value.get(n, 0.0) for n in self.names]
        if isinstance(value, list) and len(value) != len(self.names):
            raise PydanticCustomError(
                "components", "expected {n} numbers ({names}), got {got}",
                {"n": len(self.names), "names": ", ".join(self.names), "got": len(value)})
        return value


XYZ = BeforeValidator(Components(VEC3))  # Annotated[list[...], XYZ]: a vector x, y, z
LOW_HIGH = BeforeValidator(Components(("low", "high")))


class Components3(Section):
    """A map of named numbers (misalignments, sway axes): a table, or a list in order.

    Subclasses declare the components; a missing one takes its own default."""

    @model_validator(mode="before")
    @classmethod
    def _from_list(cls, value: Any) -> Any:
        names = tuple(cls.model_fields)
        if isinstance(value, list):
            if len(value) != len(names):
                raise PydanticCustomError(
                    "components", "expected {n} numbers ({names}), got {got}",
                    {"n": len(names), "names": ", ".join(names), "got": len(value)})
            return dict(zip(names, value))
        if isinstance(value, dict):
            for name in value:
                if name not in names:
                    raise PydanticCustomError(
                        "component", "{name}: unknown component, expected one of "
                        "{names}{hint}", {"name": name, "names": ", ".join(names),
                                          "hint": suggest(name, names)})
            return value
        return value

    def values(self) -> list[float]:
        """The components in declaration order."""
        return [float(getattr(self, n)) for n in type(self).model_fields]


def travel(value: Any) -> Any:
    """``[lo, hi]`` with lo < hi, or ``[]`` for an axis without stops."""
    if isinstance(value, list) and len(value) == 2 and all(
            isinstance(x, int | float) and not isinstance(x, bool) for x in value):
        lo, hi = value
        if lo == lo and hi == hi and lo >= hi:  # NaN is refused as not finite later
            raise PydanticCustomError("travel", "expected [lo, hi] deg with lo < hi, got "
                                      "{value}", {"value": value})
    elif isinstance(value, list) and value:
        raise PydanticCustomError("travel", "expected [lo, hi] deg or [] for no stops, got "
                                  "{value}", {"value": value})
    return value


Travel = Annotated[list[Annotated[float, Field(ge=-1.0e5, le=1.0e5)]],
                   Field(max_length=2), BeforeValidator(travel)]

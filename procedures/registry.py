"""Procedure names (as typed on the command line) -> their modules.

A procedure module satisfies ``bench.contracts.Procedure``: ``NAME``, ``DESCRIPTION``,
``SETTINGS`` (its ``[procedure.<name>]`` model, declared in bench/settings/procedures.py),
``build_path(cfg) -> Path`` and ``make_chain(cfg) -> Chain``; those in ``MULTI_RUN`` are
``MultiRunProcedure``s, run by their own ``run(cfg, out_dir, args)``. Modules are imported
when asked for; one that does not import is a bug and raises. mypy checks each against its
interface (below).
"""

from __future__ import annotations

import importlib
from types import ModuleType
from typing import TYPE_CHECKING, cast

from bench.contracts import MultiRunProcedure, Procedure
from bench.errors import ConfigError

PROCEDURES: dict[str, str] = {
    "self-calibration": "procedures.self_calibration",
    "rotation-alignment": "procedures.rotation_alignment",
    "nav-trial": "procedures.nav_trial",
    "compare": "procedures.compare",
    "calibration-19pos": "procedures.calibration_19pos",
    "spin-check": "procedures.spin_check",
}


# procedures made of several runs (they run themselves, not through the runner)
MULTI_RUN: frozenset[str] = frozenset({"compare"})

if TYPE_CHECKING:  # every module satisfies its interface (checked by mypy, not imported)
    from procedures import (
        calibration_19pos,
        compare,
        nav_trial,
        rotation_alignment,
        self_calibration,
        spin_check,
    )

    _CHECKED: tuple[Procedure, ...] = (calibration_19pos, nav_trial, rotation_alignment,
                                       self_calibration, spin_check)
    _CHECKED_MULTI: tuple[MultiRunProcedure, ...] = (compare,)


def get(name: str) -> Procedure:
    """The module of procedure ``name``; ConfigError (exit 2) naming it if unknown."""
    if name not in PROCEDURES:
        import difflib

        close = difflib.get_close_matches(name, list(PROCEDURES), n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ConfigError(f"unknown procedure {name!r}: expected one of "
                          f"{', '.join(PROCEDURES)}{hint}")
    return cast(Procedure, importlib.import_module(PROCEDURES[name]))


def available() -> dict[str, ModuleType]:
    """Every procedure's module, in listing order (an import error is a bug: it raises)."""
    return {name: importlib.import_module(path) for name, path in PROCEDURES.items()}


def multi_run(name: str) -> MultiRunProcedure | None:
    """The procedure ``name`` if it is made of several runs, else None; ConfigError
    (exit 2) naming it if unknown."""
    module = get(name)
    return cast(MultiRunProcedure, module) if name in MULTI_RUN else None

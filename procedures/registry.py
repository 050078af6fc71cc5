"""Procedure names (as typed on the command line) -> their modules.

A procedure module exposes ``NAME``, ``DESCRIPTION``, ``SETTINGS`` (key -> (default,
range or choices, help)), ``build_path(cfg) -> Path`` and ``make_chain(cfg) -> Chain``.
Modules are imported when asked for; one that does not import is a bug and raises.
"""

from __future__ import annotations

import importlib
from types import ModuleType

from bench.errors import ConfigError

PROCEDURES: dict[str, str] = {
    "self-calibration": "procedures.self_calibration",
    "rotation-alignment": "procedures.rotation_alignment",
    "nav-trial": "procedures.nav_trial",
    "compare": "procedures.compare",
    "calibration-19pos": "procedures.calibration_19pos",
    "spin-check": "procedures.spin_check",
}


def get(name: str) -> ModuleType:
    """The module of procedure ``name``; ConfigError (exit 2) naming it if unknown."""
    if name not in PROCEDURES:
        import difflib

        close = difflib.get_close_matches(name, list(PROCEDURES), n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ConfigError(f"unknown procedure {name!r}: expected one of "
                          f"{', '.join(PROCEDURES)}{hint}")
    return importlib.import_module(PROCEDURES[name])


def available() -> dict[str, ModuleType]:
    """Every procedure's module, in listing order (an import error is a bug: it raises)."""
    return {name: importlib.import_module(path) for name, path in PROCEDURES.items()}

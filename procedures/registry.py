"""Procedure names (as typed on the command line) -> their modules.

A procedure module exposes ``NAME``, ``DESCRIPTION``, ``SETTINGS`` (key -> (default,
range or choices, help)), ``build_path(cfg) -> Path`` and ``make_chain(cfg) -> Chain``.
Modules are imported when asked for, so a missing or broken one names itself.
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
    try:
        return importlib.import_module(PROCEDURES[name])
    except ModuleNotFoundError as exc:
        if exc.name == PROCEDURES[name]:
            raise ConfigError(f"procedure {name!r} is not available in this build "
                              f"(module {PROCEDURES[name]} is missing)") from None
        raise


def available() -> dict[str, ModuleType]:
    """Every procedure whose module imports, in listing order."""
    out = {}
    for name, path in PROCEDURES.items():
        try:
            out[name] = importlib.import_module(path)
        except ModuleNotFoundError:
            continue  # a part not built yet (or its dependency): not listed
    return out

"""Application errors and their exit codes (cli.md).

The navigation core's errors (``bench.nav.errors``) are its own; they are re-exported
here and end a run as a hardware-or-data fault (``exit_code_of``: exit 4).
"""

from __future__ import annotations

from bench.nav.errors import FilterDiverged, NavError

__all__ = ["EXIT_ABORTED", "EXIT_FAULT", "EXIT_INTERNAL", "EXIT_OK", "EXIT_USAGE", "Aborted",
           "BenchError", "ConfigError", "FilterDiverged", "NavError", "PathLimitError",
           "exit_code_of"]

EXIT_OK = 0
EXIT_INTERNAL = 1
EXIT_USAGE = 2
EXIT_ABORTED = 3
EXIT_FAULT = 4


class BenchError(Exception):
    """Base of user-facing errors; ``exit_code`` is what the CLI returns."""

    exit_code = EXIT_INTERNAL


class ConfigError(BenchError):
    """A config key that is unknown, or a value outside its range: names the key."""

    exit_code = EXIT_USAGE


class PathLimitError(BenchError):
    """A rotation path that breaks a table limit, found before anything moved."""

    exit_code = EXIT_USAGE


class Aborted(BenchError):
    """The operator stopped the run (Ctrl-C, SIGTERM)."""

    exit_code = EXIT_ABORTED


def exit_code_of(exc: BaseException) -> int | None:
    """The exit code of a user-facing error of the application or of its navigation
    core; None for anything else (a driver error, or a bug)."""
    if isinstance(exc, BenchError):
        return exc.exit_code
    if isinstance(exc, NavError):
        return EXIT_FAULT
    return None

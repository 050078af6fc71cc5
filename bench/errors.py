"""Application errors and their exit codes (cli.md)."""

from __future__ import annotations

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


class FilterDiverged(BenchError):
    """A Kalman filter went non-positive-definite or its innovations exploded."""

    exit_code = EXIT_FAULT

"""How a run ended: its outcome, and the status and exit code (cli.md) of the exception
that ended it."""

from __future__ import annotations

from dataclasses import dataclass, field

from bench.errors import EXIT_ABORTED, EXIT_FAULT, EXIT_INTERNAL, EXIT_USAGE, Aborted, exit_code_of
from drivers.errors import DeviceError, UsageError


@dataclass
class RunOutcome:
    """How a run ended, and what it produced."""

    status: str                  # completed | aborted | failed
    reason: str | None
    exit_code: int
    t_imu_s: float
    samples: int
    processing: dict = field(default_factory=dict)
    error: BaseException | None = None
    stop_failures: list[str] = field(default_factory=list)


def classify(exc: BaseException) -> tuple[str, int]:
    """(status, exit code) of an exception that ended a run."""
    if isinstance(exc, (Aborted, KeyboardInterrupt)):
        return "aborted", EXIT_ABORTED
    code = exit_code_of(exc)
    if code is not None:
        return "failed", code
    if isinstance(exc, UsageError):
        return "failed", EXIT_USAGE
    if isinstance(exc, DeviceError):
        return "failed", EXIT_FAULT
    return "failed", EXIT_INTERNAL

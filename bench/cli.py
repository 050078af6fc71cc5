"""The ``bench`` command: a dispatcher over the modules in ``bench.commands``.

Each command module exposes ``register(subparsers)`` and keeps its heavy imports inside
the function it runs, so ``bench --help`` starts fast. User errors print one line and
return the exit code of cli.md; only a bug prints a traceback (exit 1). SIGINT and
SIGTERM are handled from the first line (bench/signals.py): exit 3.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from bench import __version__
from bench.errors import (
    EXIT_ABORTED,
    EXIT_FAULT,
    EXIT_INTERNAL,
    EXIT_USAGE,
    BenchError,
    exit_code_of,
)
from bench.signals import PROCESS

COMMAND_MODULES = ("run", "replay", "procedures", "observability", "path", "imu", "table",
                   "sim", "campaign", "export")


class Parser(argparse.ArgumentParser):
    """argparse with its usage errors on one line (``bench run: --speed: ...``), exit 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_USAGE, f"{self.prog}: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="bench",
        description="Test-bench controller for rotating FOG inertial navigation systems.")
    parser.add_argument("--version", action="version", version=f"rins-bench {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(f"bench.commands.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """The process entry (``argv`` None: signals handled for the process's life, and it
    ends at once) or an in-process call (handlers restored on return)."""
    if argv is None:
        PROCESS.install(deferred=True)
        _rarer_full_collections()
        _log_to_stderr()
        try:
            code = _main(None)
        finally:
            PROCESS.settle()  # the record is final: a late signal changes nothing
        _exit(code)
    with PROCESS.guarding():
        return _main(argv)


FULL_COLLECTION_EVERY = 100  # younger collections between full ones (Python's default: 10)


def _rarer_full_collections() -> None:
    """A bench process's heap is mostly its libraries (numba, matplotlib, Rerun), which
    live as long as it does: each full garbage collection scans them all, 40-170 ms in a
    nav-trial, and finds next to nothing. The young generations, where a run's garbage
    dies, are collected as before."""
    import gc

    young, middle, _ = gc.get_threshold()
    gc.set_threshold(young, middle, FULL_COLLECTION_EVERY)


def _log_to_stderr() -> None:
    """Warnings and errors logged anywhere in the bench (a table axis that did not stop,
    a dropped viewer) reach stderr as lines like its own: ``bench: <message>``."""
    import logging

    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("bench: %(message)s"))
    handler.setLevel(logging.WARNING)
    logging.getLogger().addHandler(handler)


def _exit(code: int) -> None:
    """End the process now: every file of the run is closed and synced by then, so the
    interpreter's teardown of native libraries (seconds, after Ctrl-C too) is skipped."""
    import atexit
    import os

    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe: nothing more to say
            pass
    os._exit(code)


def _main(argv: list[str] | None) -> int:
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        if not getattr(args, "func", None):
            parser.print_help()
            return EXIT_USAGE
        if args.command != "run":  # a run names its phases itself (bench/session.py)
            PROCESS.enter(args.command)
        return int(args.func(args) or 0)
    except KeyboardInterrupt as exc:
        print(f"bench: {exc or 'interrupted'}", file=sys.stderr)
        return EXIT_ABORTED
    except BrokenPipeError:  # output piped into `head` and closed: not an error
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except BenchError as exc:
        print(f"bench: {exc}", file=sys.stderr)
        return exc.exit_code
    except Exception as exc:  # noqa: BLE001 - map driver errors to exit codes
        from drivers.errors import DeviceError, UsageError

        code = exit_code_of(exc)  # the navigation core's errors: a fault of the data
        if code is None and isinstance(exc, UsageError):
            code = EXIT_USAGE
        elif code is None and isinstance(exc, DeviceError):
            code = EXIT_FAULT
        if code is not None:
            print(f"bench: {exc}", file=sys.stderr)
            return code
        import traceback

        traceback.print_exc()
        tb = traceback.extract_tb(exc.__traceback__)[-1]
        print(f"bench: internal error at {tb.filename}:{tb.lineno}: {exc!r}", file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":
    raise SystemExit(main())

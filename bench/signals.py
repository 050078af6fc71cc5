"""SIGINT, SIGTERM and SIGHUP, from the first line of a ``bench`` process to its exit.

SIGHUP (the terminal closed, an SSH session dropped) is a stop like SIGTERM: the
table is stopped and the run recorded as aborted, instead of the process dying with
the axes still moving.

``PROCESS`` is the process-wide guard. Installed at start-up (``install``), it records
the first signal and the phase the process was in, and raises :class:`Interrupted` (a
``KeyboardInterrupt``) in the main thread, so whatever the process was doing (loading
kernels, opening devices, processing, writing the report) ends at once and the run is
recorded as aborted with that phase. While deferred (start-up, before the run directory
records anything, and every section that writes the record or closes devices) a signal
is only recorded, and raised at the next phase boundary (``enter``) or ``check``.
A second SIGINT raises again (the operator insists); a second SIGTERM or SIGHUP does
not.

The runner drives the table in its own window (``Signals``): there a signal only sets a
flag, checked after every batch, so the axes are stopped in order within a batch of IMU
time. Leaving that window starts the processing phase of the run.

A signal is never raised inside Python code that C called back (llvmlite's object-cache
hooks, which every numba compile and cache load goes through): ctypes would print the
exception and drop it, and the C side would go on with the hook half done (the signal
lost, or a crash). Nor inside a module being imported: the module is dropped, but what
it registered elsewhere stays, and importing it again fails (numba's first compile
imports its typing registries). Nor inside numba's loading of those registries
(``refresh``): each is read through a generator that the exception would end, and every
later compile in the process would then fail. Nor inside the logging module, whose
lock functions are also fork hooks (raised in ``_releaseLock`` as the devices' process
forks, the exception is dropped and the lock stays taken: the next thread that logs
waits for ever), nor inside the start of a child process (multiprocessing's fork, a
``subprocess.Popen``'s fork and exec: the child would run on with nothing in the bench
that knows its pid, to stop or wait for it). There the signal is held and handled again
``REDELIVER_S`` later. A signal raised where Python drops the exception after all (a
``__del__``, a weakref callback, a fork hook of another library) reaches
``sys.unraisablehook``, and is handled again the same way instead of being lost.
"""

from __future__ import annotations

import _thread
import contextlib
import os
import signal
import sys
import threading
from collections.abc import Iterator
from typing import Any

HANDLED = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
# Python that C calls back: an exception raised there is dropped by ctypes
_CALLBACK_PATHS = (f"{os.sep}llvmlite{os.sep}binding{os.sep}",)
# the import system's frames, under the code of every module being imported
_IMPORT_FILES = ("<frozen importlib._bootstrap>", "<frozen importlib._bootstrap_external>")
# functions that hold a signal (file, name): numba's typing and target registries,
# read through generators (templates.py); the start of a child process
_HELD_FUNCTIONS = ((f"numba{os.sep}core{os.sep}base.py", "refresh"),
                   (f"numba{os.sep}core{os.sep}typing{os.sep}context.py", "refresh"),
                   (f"multiprocessing{os.sep}popen_fork.py", "_launch"),
                   (f"{os.sep}subprocess.py", "_execute_child"))
# the logging module, whose lock functions are also fork hooks: every frame holds
_LOGGING_FILE = f"{os.sep}logging{os.sep}__init__.py"
REDELIVER_S = 0.005  # a signal held there is handled again this much later


def unsafe_to_raise(frame: Any) -> bool:
    """True when ``frame`` (a signal handler's) runs inside a call from C to Python,
    inside an import, inside numba's loading of its registries, inside the logging
    module, inside the start of a child process or inside the guard's own
    ``sys.unraisablehook``."""
    while frame is not None:
        code = frame.f_code
        name = code.co_filename
        if name in _IMPORT_FILES or any(path in name for path in _CALLBACK_PATHS):
            return True
        if name.endswith(_LOGGING_FILE) or code in _GUARD_HOOKS:
            return True
        if any(name.endswith(f) and code.co_name == fn for f, fn in _HELD_FUNCTIONS):
            return True
        frame = frame.f_back
    return False


def _again_soon(signum: int) -> None:
    """Run the Python handler of ``signum`` again shortly, in the main thread (nothing if
    Python no longer handles it)."""
    timer = threading.Timer(REDELIVER_S, _thread.interrupt_main, args=(signum,))
    timer.daemon = True
    timer.start()


class Interrupted(KeyboardInterrupt):
    """The operator stopped the process (SIGINT, SIGTERM, SIGHUP) during ``phase``."""

    def __init__(self, signal_name: str, phase: str) -> None:
        super().__init__(f"stopped by {signal_name} (phase: {phase})")
        self.signal_name = signal_name
        self.phase = phase

    def __str__(self) -> str:
        return str(self.args[0])


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


class ProcessSignals:
    """The process-wide guard; see the module docstring."""

    def __init__(self) -> None:
        self._old: dict[int, Any] = {}
        self._reset()

    def _reset(self) -> None:
        self.installed = False
        self.received: str | None = None
        self.phase = "start-up"
        self.phase_at_signal: str | None = None
        self._deferred = False
        self._raised = False
        self._held = False  # a signal to raise once out of a native callback or an import
        self._signum: int = signal.SIGINT  # the first signal: handled again if held or dropped
        self._old = {}
        self._old_unraisable: Any = None

    def install(self, *, deferred: bool = True) -> None:
        """Handle the signals of ``HANDLED`` from now on (main thread only; else a no-op)."""
        if self.installed or not _main_thread():
            return
        self._deferred = deferred  # first: a signal may come as soon as a handler is in
        for sig in HANDLED:
            self._old[sig] = signal.signal(sig, self._handler)
        self._old_unraisable = sys.unraisablehook
        sys.unraisablehook = self._unraisable
        self.installed = True

    def uninstall(self) -> None:
        """Restore the handlers found at ``install`` and forget any signal."""
        if not self.installed:
            return
        self._deferred = True  # a signal while the old handlers go back is only recorded
        for sig, old in self._old.items():
            signal.signal(sig, old)
        if sys.unraisablehook == self._unraisable:
            sys.unraisablehook = self._old_unraisable
        self._reset()

    def _handler(self, signum: int, frame: Any) -> None:
        first = self.received is None
        if first:
            self.received = signal.Signals(signum).name
            self.phase_at_signal = self.phase
            self._signum = signum
        if self._deferred:
            return
        if first or signum == signal.SIGINT or self._held:
            if unsafe_to_raise(frame):
                self._hold(signum)
                return
            self._held = False
            self._raise()

    def _hold(self, signum: int) -> None:
        self._held = True
        _again_soon(signum)

    def _unraisable(self, unraisable: Any) -> None:
        """Python dropped an exception: an :class:`Interrupted` of this guard's is held
        and raised again shortly; anything else goes to the hook found at install."""
        if isinstance(unraisable.exc_value, Interrupted) and self._raised:
            self._raised = False
            self._hold(self._signum)
            return
        self._old_unraisable(unraisable)

    def _raise(self) -> None:
        self._raised = True
        raise Interrupted(self.received or "SIGINT", self.phase_at_signal or self.phase)

    def note(self, signal_name: str) -> None:
        """A signal the runner's window already acted on (no second raise for it)."""
        if self.installed and self.received is None:
            self.received, self.phase_at_signal = signal_name, self.phase
            self._raised = True

    def check(self) -> None:
        """Raise a recorded signal not yet acted on."""
        if self.received is not None and not self._raised:
            self._raise()

    def enter(self, phase: str) -> None:
        """A phase boundary: name the phase, stop deferring, raise a pending signal."""
        self.phase = phase
        self._deferred = False
        self.check()

    @contextlib.contextmanager
    def deferred(self) -> Iterator[None]:
        """Within: a signal is recorded only (writing the record, closing devices)."""
        before = self._deferred
        self._deferred = True
        try:
            yield
        finally:
            self._deferred = before

    def settle(self) -> None:
        """The record is final: from now on a signal is only recorded."""
        self._deferred = True

    @contextlib.contextmanager
    def guarding(self) -> Iterator[ProcessSignals]:
        """Installed for the block if it was not (main thread only), then restored.
        A signal an earlier block already acted on is forgotten; one still pending is
        kept, and acted on at this block's first phase boundary."""
        mine = not self.installed and _main_thread()
        if mine:
            self.install(deferred=True)
        elif self._raised:
            self.received, self.phase_at_signal, self._raised = None, None, False
        try:
            yield self
        finally:
            if mine:
                self.uninstall()


# the guard's own hook, where Python drops what is raised (a signal handled again while
# the hook still runs, on a loaded host, would be lost there)
_GUARD_HOOKS = frozenset({ProcessSignals._unraisable.__code__})
PROCESS = ProcessSignals()


class Signals:
    """The runner's window: SIGINT/SIGTERM/SIGHUP set a flag (a second SIGINT raises at once);
    the handlers found are restored on exit, and the process guard learns the signal."""

    def __init__(self) -> None:
        self.received: str | None = None
        self._old: dict[int, Any] = {}

    def _handler(self, signum: int, frame: Any) -> None:
        if self.received is not None and signum == signal.SIGINT:
            if unsafe_to_raise(frame):
                _again_soon(signum)
                return
            raise KeyboardInterrupt
        self.received = signal.Signals(signum).name

    def __enter__(self) -> Signals:
        if _main_thread():
            for sig in HANDLED:
                self._old[sig] = signal.signal(sig, self._handler)
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        if PROCESS.installed and PROCESS.phase == "running":
            PROCESS.phase = "processing"
        if self.received is not None:
            PROCESS.note(self.received)

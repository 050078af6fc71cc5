"""The process's signal guard (bench/signals.py) never raises inside Python code that C
called back, nor inside an import: a SIGTERM that arrives while numba's compile is in
llvmlite's object-cache hook, or while a module is imported, is held until the hook has
returned or the module is whole, then raised."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from _signal_probe import SIGNAL_ONCE

ROOT = Path(__file__).resolve().parents[1]

# after a probe's set-up: a first compile that the SIGTERM interrupts, then a second
# compile in the same process (numba must still work), and whether the signal was sent
# where the probe meant it to be
_COMPILE_TWICE = """
import time
from numba import njit
from bench.signals import PROCESS, Interrupted

PROCESS.install(deferred=False)
PROCESS.enter("compiling")
try:
    @njit(cache=False)
    def twice(v):
        return 2 * v

    twice(21)
    spin()
except Interrupted as exc:
    print(f"{exc} | compiled: {twice(21)} | signalled inside: {bool(hit)}")
"""

# a fresh (uncached) compile whose object-cache hook receives a SIGTERM and runs Python
# bytecodes before it returns: the guard's handler runs there, inside the callback
_PROBE = """
import numba.core.codegen as cg

hook = cg.CPUCodeLibrary.__dict__["_object_compiled_hook"].__func__

def signalled_hook(cls, ll_module, buf):
    signal_once()
    return hook(cls, ll_module, buf)

cg.CPUCodeLibrary._object_compiled_hook = classmethod(signalled_hook)
"""


def _probe(code: str, *args: str) -> subprocess.CompletedProcess:
    """Run ``code`` after ``SIGNAL_ONCE`` in a new interpreter; assert it exited 0."""
    p = subprocess.run([sys.executable, "-c", SIGNAL_ONCE + code, *args],
                       capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert p.returncode == 0, p.stderr
    return p


def _interrupted_compile(probe: str) -> str:
    """Run ``probe`` and the two compiles; assert the first was interrupted and the second
    compiled; its stderr."""
    p = _probe(probe + _COMPILE_TWICE)
    assert p.stdout.strip() == ("stopped by SIGTERM (phase: compiling) | compiled: 42 | "
                                "signalled inside: True"), (p.stdout, p.stderr)
    return p.stderr


def test_a_signal_inside_a_native_callback_is_raised_once_it_has_returned():
    err = _interrupted_compile(_PROBE)
    assert "Exception ignored" not in err, err


# a fresh compile whose first read of a numba registry (a generator the loader keeps)
# receives a SIGTERM and runs Python bytecodes before it yields
_REGISTRY_PROBE = """
import numba.core.utils as utils

stream_list = utils.stream_list

def signalled_stream_list(lst):
    def registrations():
        signal_once()
        yield from stream_list(lst)
    return registrations()

utils.stream_list = signalled_stream_list
"""


def test_a_signal_inside_numbas_registry_loading_leaves_numba_usable():
    """Raised inside the registry's generator, the signal would end it, and the compile
    after the abort would fail (StopIteration); held, it is raised after the loading."""
    _interrupted_compile(_REGISTRY_PROBE)


# a module that registers itself elsewhere and receives a SIGTERM while it is imported
_IMPORTED = """
import os, signal, sys
sys.probe_registry.append(__name__)
os.kill(os.getpid(), signal.SIGTERM)
total = 0
for i in range(300000):
    total += i
WHOLE = True
"""

_IMPORT_PROBE = """
import sys, time
from bench.signals import PROCESS, Interrupted

sys.path.insert(0, sys.argv[1])
sys.probe_registry = []
PROCESS.install(deferred=False)
PROCESS.enter("importing")
try:
    import signalled_module
    spin()
except Interrupted as exc:
    module = sys.modules.get("signalled_module")
    print(f"{exc} | whole: {getattr(module, 'WHOLE', False)} | "
          f"registered: {sys.probe_registry}")
"""


def test_a_signal_inside_an_import_is_raised_once_the_module_is_whole(tmp_path):
    (tmp_path / "signalled_module.py").write_text(_IMPORTED)
    p = _probe(_IMPORT_PROBE, str(tmp_path))
    assert p.stdout.strip() == ("stopped by SIGTERM (phase: importing) | whole: True | "
                                "registered: ['signalled_module']"), (p.stdout, p.stderr)


# a SIGTERM inside the logging module's lock release, which is also the fork hook that
# runs in the parent as multiprocessing forks a child (as the devices' process is made)
_FORK_PROBE = """
import logging, multiprocessing, threading, time
from bench.signals import PROCESS, Interrupted

class SignalledLock:
    def __init__(self, lock):
        self.lock = lock
    def release(self):
        signal_once()
        self.lock.release()
    def __getattr__(self, name):
        return getattr(self.lock, name)

def child():
    time.sleep(0.2)

logging._lock = SignalledLock(logging._lock)
PROCESS.install(deferred=False)
PROCESS.enter("opening devices")
try:
    process = multiprocessing.get_context("fork").Process(target=child)
    process.start()
    spin()
except Interrupted as exc:
    logger = threading.Thread(target=lambda: logging.getLogger("probe").warning("logged"),
                              daemon=True)
    logger.start()
    logger.join(5.0)
    process.join(5.0)
    print(f"{exc} | another thread logs: {not logger.is_alive()} | "
          f"child joined: {process.exitcode == 0} | signalled inside: {bool(hit)}")
"""


def test_a_signal_as_the_devices_process_forks_leaves_logging_usable():
    """Raised inside logging's ``_releaseLock`` (a fork hook), the signal would be dropped
    and the lock kept: the run would go on, and hang at the first log of another thread."""
    p = _probe(_FORK_PROBE)
    assert p.stdout.strip() == ("stopped by SIGTERM (phase: opening devices) | another "
                                "thread logs: True | child joined: True | signalled "
                                "inside: True"), (p.stdout, p.stderr)
    assert "Exception ignored" not in p.stderr, p.stderr


# a SIGTERM inside a finaliser: Python drops what a __del__ raises
_FINALISER_PROBE = """
import time
from bench.signals import PROCESS, Interrupted

class Finalised:
    def __del__(self):
        signal_once()

PROCESS.install(deferred=False)
PROCESS.enter("processing")
try:
    Finalised()
    spin()
except Interrupted as exc:
    print(f"{exc} | signalled inside: {bool(hit)}")
"""


def test_a_signal_dropped_in_a_finaliser_is_raised_again():
    p = _probe(_FINALISER_PROBE)
    assert p.stdout.strip() == ("stopped by SIGTERM (phase: processing) | signalled "
                                "inside: True"), (p.stdout, p.stderr)
    assert "Exception ignored" not in p.stderr, p.stderr


# a SIGTERM just after a subprocess.Popen's fork and exec, before Popen has returned
_POPEN_PROBE = """
import subprocess, sys, time
from bench.signals import PROCESS, Interrupted

fork_exec = subprocess._fork_exec

def signalled_fork_exec(*args):
    pid = fork_exec(*args)
    signal_once()
    return pid

subprocess._fork_exec = signalled_fork_exec
PROCESS.install(deferred=False)
PROCESS.enter("opening devices")
child = None
try:
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    spin()
except Interrupted as exc:
    print(f"{exc} | child known: {child is not None and child.wait(5.0) == 0} | "
          f"signalled inside: {bool(hit)}")
"""


def test_a_signal_as_a_child_process_starts_leaves_the_child_known():
    """Raised inside ``Popen``'s start, after the fork, the signal would leave a child
    running that nothing in the bench can stop or wait for."""
    p = _probe(_POPEN_PROBE)
    assert p.stdout.strip() == ("stopped by SIGTERM (phase: opening devices) | child "
                                "known: True | signalled inside: True"), (p.stdout, p.stderr)


# the same, with the signal handled again while the guard's hook still runs (as a loaded
# host's late timer does): at once, on the hook's next call
_HOOK_PROBE = """
import _thread
import bench.signals as guard

again_soon = guard._again_soon
again = []

def nothing():
    pass

def again_at_once(signum):
    if again:
        return again_soon(signum)
    again.append(signum)
    _thread.interrupt_main(signum)
    nothing()

guard._again_soon = again_at_once
"""


def test_a_signal_handled_again_inside_the_guards_hook_is_not_lost():
    p = _probe(_HOOK_PROBE + _FINALISER_PROBE)
    assert p.stdout.strip() == ("stopped by SIGTERM (phase: processing) | signalled "
                                "inside: True"), (p.stdout, p.stderr)
    assert "Exception ignored" not in p.stderr, p.stderr


def _signal_in_the_window(monkeypatch, signum: int):
    """``signal.signal`` that runs the new handler as if ``signum`` came right after it
    was installed for that signal (before the guard has finished installing)."""
    import signal as _signal

    real = _signal.signal

    def install_then_signal(sig, handler):
        old = real(sig, handler)
        if sig == signum and callable(handler):
            handler(signum, sys._getframe())
        return old

    monkeypatch.setattr(_signal, "signal", install_then_signal)


def test_a_signal_while_the_guard_installs_is_recorded_not_raised(monkeypatch):
    """``python -m bench`` installs the guard first of all: a SIGTERM between two of its
    handlers is recorded (exit 3 at the first phase boundary), not raised from
    ``install`` as a traceback."""
    import signal as _signal

    from bench.signals import Interrupted, ProcessSignals

    guard = ProcessSignals()
    _signal_in_the_window(monkeypatch, _signal.SIGTERM)
    try:
        guard.install(deferred=True)
        assert guard.received == "SIGTERM" and guard.phase_at_signal == "start-up"
        try:
            guard.enter("loading kernels")
        except Interrupted as exc:
            assert "SIGTERM" in str(exc) and "start-up" in str(exc)
        else:
            raise AssertionError("the recorded signal was not raised at the boundary")
    finally:
        monkeypatch.undo()
        guard.uninstall()


def test_a_signal_while_the_guard_uninstalls_is_not_raised(monkeypatch):
    import signal as _signal

    from bench.signals import ProcessSignals

    guard = ProcessSignals()
    guard.install(deferred=False)
    guard.enter("processing")
    _signal_in_the_window(monkeypatch, _signal.SIGTERM)
    try:
        # the old handler goes back for each signal: make "the old one" ours, so the
        # simulated signal lands on the guard's handler while it uninstalls
        guard._old = {sig: guard._handler for sig in guard._old}
        guard.uninstall()
    finally:
        monkeypatch.undo()
        for sig in (_signal.SIGINT, _signal.SIGTERM, _signal.SIGHUP):
            _signal.signal(sig, _signal.default_int_handler if sig == _signal.SIGINT
                           else _signal.SIG_DFL)

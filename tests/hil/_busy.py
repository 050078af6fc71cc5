"""A busy host for the tests that show a simulated run does not depend on it: more busy
processes than cores on the bench's core, and a freezer that stops the bench's device
threads (ptrace) for 0.4-1.2 s at a time while its runner goes on."""

from __future__ import annotations

import ctypes
import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path as FsPath

import _forked

_LIBC = ctypes.CDLL(None, use_errno=True)
_LIBC.ptrace.argtypes = [ctypes.c_long, ctypes.c_long, ctypes.c_void_p, ctypes.c_void_p]
_LIBC.ptrace.restype = ctypes.c_long
_SEIZE, _INTERRUPT, _DETACH, _WALL = 0x4206, 0x4207, 17, 0x40000000


def _session_threads(sid: int) -> list[int]:
    """Every thread but the main one of every process in session ``sid``: the bench's
    device emulators, drivers' bus threads, recorder; not the runner itself."""
    tids = []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            stat = FsPath(f"/proc/{pid}/stat").read_text()
            if int(stat.rsplit(")", 1)[1].split()[3]) != sid:
                continue
            tids += [int(t) for t in os.listdir(f"/proc/{pid}/task") if t != pid]
        except (OSError, ValueError, IndexError):
            continue
    return tids


def _stopped_or_gone(tid: int) -> bool | None:
    """True once a seized thread has stopped, False if it has gone, None if neither yet."""
    try:
        pid, _ = os.waitpid(tid, os.WNOHANG | _WALL)
    except ChildProcessError:
        return False
    return True if pid == tid else None


class Busy:
    """More busy processes than cores, and a freezer: every 1-3 s (the first two times
    within 0.3-1 s) it stops every thread but the main one of the bench under test
    (ptrace, one thread at a time: the runner goes on while its devices get no CPU) for
    0.6-1.2 s. Seeded, so a failure repeats.

    The bench under test and the busy processes share one core (``CORE``): three busy
    processes on the bench's one core, while the machine's other cores go on with the
    other tests of the suite (pytest-xdist) undisturbed."""

    def __init__(self, seed: int = 11) -> None:
        self._rng = random.Random(seed)
        self._hogs: list[subprocess.Popen] = []
        self._stop = threading.Event()
        self._sid: int | None = None
        self.freezes = 0
        self._thread = threading.Thread(target=self._freeze_loop, daemon=True)

    def __enter__(self) -> Busy:
        for _ in range(3):
            self._hogs.append(subprocess.Popen([sys.executable, "-c", "while True: pass"],
                                               preexec_fn=_on_the_busy_core))
        self._thread.start()
        return self

    def watch(self, proc: subprocess.Popen) -> None:
        self._sid = os.getsid(proc.pid)

    def _freeze_loop(self) -> None:
        strays: set[int] = set()  # seized threads that had not stopped when asked
        # the first two freezes come soon and are shorter, so that even a short run (a
        # warm self-calibration takes about 2 s on a quiet machine) gets both whatever
        # the machine's speed: both are over within 1.4 s; then every 1-3 s, 0.6-1.2 s
        while not self._stop.wait(self._rng.uniform(0.1, 0.3) if self.freezes < 2
                                  else self._rng.uniform(1.0, 3.0)):
            self._release(strays)
            if self._sid is None:
                continue
            early = self.freezes < 2
            stopped = self._freeze(_session_threads(self._sid), strays)
            if stopped:
                self.freezes += 1
            time.sleep(self._rng.uniform(0.4, 0.8) if early else self._rng.uniform(0.6, 1.2))
            for tid in stopped:
                if _LIBC.ptrace(_DETACH, tid, None, None) != 0:
                    strays.add(tid)  # it died stopped: its exit is ours to reap
        deadline = time.monotonic() + 2.0
        while strays and time.monotonic() < deadline:
            self._release(strays)
            time.sleep(0.01)

    @staticmethod
    def _freeze(tids: list[int], strays: set[int]) -> list[int]:
        """Stop each thread (seize, interrupt, wait for its stop without blocking: a
        thread that exits or never stops within 0.5 s is left to ``_release``)."""
        pending = set()
        for tid in tids:
            if _LIBC.ptrace(_SEIZE, tid, None, None) == 0:
                _LIBC.ptrace(_INTERRUPT, tid, None, None)
                pending.add(tid)
        stopped: list[int] = []
        deadline = time.monotonic() + 0.5
        while pending and time.monotonic() < deadline:
            for tid in list(pending):
                if _stopped_or_gone(tid) is not None:
                    pending.discard(tid)
                    stopped.append(tid)
            time.sleep(0.002)
        strays |= pending
        return stopped

    @staticmethod
    def _release(strays: set[int]) -> None:
        """Detach the strays that have stopped since, and reap those that died while
        seized: until the tracer has waited for a traced thread's exit, its process
        keeps its file descriptors, so the bench under test would never seem to end."""
        for tid in list(strays):
            if _stopped_or_gone(tid) is not None:
                _LIBC.ptrace(_DETACH, tid, None, None)
                strays.discard(tid)

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()
        for hog in self._hogs:
            hog.kill()
            hog.wait()


CORE = max(os.sched_getaffinity(0))  # the core the bench shares with the busy processes


def _on_the_busy_core() -> None:
    os.sched_setaffinity(0, {CORE})


def bench(cmd: list[str], busy: Busy | None = None, timeout: float = 900) -> str:
    """Run ``cmd`` (a bench command) to exit 0, on the busy core under ``busy`` if given;
    returns its stderr."""
    p = _forked.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                      start_new_session=True,
                      preexec_fn=_on_the_busy_core if busy is not None else None)
    if busy is not None:
        busy.watch(p)
    try:
        _, stderr = p.communicate(timeout=timeout)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 0, stderr[-3000:]
    return stderr

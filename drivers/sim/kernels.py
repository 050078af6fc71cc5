"""The compiled kernels of a simulated run, ready before any simulated device serves.

On a cold numba cache the world kernel (``_world_loop._run``) is the longest compile of
a run, and numba's type inference holds the GIL while it compiles. ``CompiledAside``
compiles it in child processes that write numba's on-disk cache, while this process
loads or compiles the other kernels of the run (the IMU decoder's, the encoder's); on
leaving, it waits for them, so the first call of the kernel, in this process or
another, is a cache load. On a warm cache no child starts.

Two forked children share the work: one compiles the kernel's separately compiled
per-node helpers (``_helpers``, with the signatures the kernel calls them with), the
other the kernel itself, whose front end runs meanwhile; when its type inference reaches
a helper it waits until the first child has cached it, and then loads it (LLVM still
inlines the helper: the machine code is the same as a compile in one process). Forks need no second
interpreter start-up, and numba is already imported. When this process runs another
thread, one child ``python -m drivers.sim.kernels`` compiles everything. The children run
the code path of a run (``World.step``), so they compile the signatures the run uses; if
they fail, the first step compiles here as it would without them.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from drivers.sim.parent_death import die_with_parent

ROOT = Path(__file__).resolve().parent.parent.parent
BEHIND_NICE = 10  # the niceness of this process's compiles while the children compile


def world_kernel_cached() -> bool:
    """True when numba's cache holds an entry for the world kernel that is fresh for
    its source (or when that cannot be told: then nothing is compiled aside)."""
    from drivers.sim import _world_loop

    try:
        index = _world_loop._run._cache._cache_file._load_index()
    except Exception:  # noqa: BLE001 - numba's cache layout is not public: assume cached
        return True
    return bool(index)


def _init_numba() -> None:
    """Load numba's typing and lowering registries (done on a first compile or cache
    load, about 0.3 s of CPU)."""
    from numba.core.registry import cpu_target

    cpu_target.typing_context.refresh()
    cpu_target.target_context.refresh()


def _helpers() -> list[tuple[Any, tuple]]:
    """(dispatcher, signature) of the world kernel's helpers that another process
    compiles, in the order its type inference asks for them: the per-node ones, which
    the kernel reaches last (it compiles its small array helpers itself, first, so it
    does not wait)."""
    from numba import types as nt

    from drivers.sim import _world_motion as wm

    f8, b1, i8 = nt.float64, nt.boolean, nt.int64
    return [(wm._axis_trig, (nt.UniTuple(f8, 5), f8, i8, nt.Tuple((i8, f8, f8)))),
            (wm._attitude, (f8, f8, f8, nt.UniTuple(f8, 3), nt.UniTuple(f8, 6), b1)),
            (wm._core, (nt.UniTuple(f8, 21), b1, b1, nt.UniTuple(f8, 3), nt.UniTuple(f8, 11),
                        b1, nt.UniTuple(f8, 6), b1))]


def compile_helpers(ready_fd: int | None = None) -> None:
    """Compile (or load) the world kernel's helpers into numba's cache; after each, write
    its index (one byte) to ``ready_fd``."""
    for i, (dispatcher, sig) in enumerate(_helpers()):
        dispatcher.compile(sig)
        if ready_fd is not None:
            os.write(ready_fd, bytes([i]))


def _compile_after_helpers(ready_fd: int) -> None:
    """Compile the world kernel; each helper waits until the helpers' child has written
    its index (or has ended), then is loaded from the cache."""
    done: set[int] = set()
    ended = False

    def wait(i: int) -> None:
        nonlocal ended
        while i not in done and not ended:
            got = os.read(ready_fd, 64)
            ended = not got
            done.update(got)

    for i, (dispatcher, _) in enumerate(_helpers()):
        compile_ = dispatcher.compile

        def compile_when_ready(sig: Any, i: int = i, compile_: Any = compile_) -> Any:
            wait(i)
            return compile_(sig)

        dispatcher.compile = compile_when_ready  # this process only: it exits after
    main()


class _Children:
    """The compiling children: forks (pids) or one spawned interpreter (Popen)."""

    def __init__(self, pids: list[int] | None = None,
                 proc: subprocess.Popen | None = None) -> None:
        self.pids, self.proc = pids or [], proc

    @property
    def forked(self) -> bool:
        return bool(self.pids)

    def wait(self) -> int:
        """Wait for every child; the first non-zero exit code, else 0."""
        if self.proc is not None:
            return self.proc.wait()
        codes = [os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1]) for pid in self.pids]
        return next((c for c in codes if c), 0)

    def kill(self) -> None:
        if self.proc is not None:
            self.proc.kill()
        for pid in self.pids:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


def _fork(parent: int, job: Callable[[], None], close: tuple[int, ...] = ()) -> int:
    """Fork a child that runs ``job`` quietly and leaves without the parent's exits."""
    pid = os.fork()
    if pid == 0:
        code = 1
        try:
            for fd in close:
                os.close(fd)
            die_with_parent(parent)
            quiet = os.open(os.devnull, os.O_WRONLY)
            os.dup2(quiet, 1)
            os.dup2(quiet, 2)
            job()
            code = 0
        finally:
            os._exit(code)
    return pid


def start_world_compile() -> _Children | None:
    """Child processes compiling the world kernel into numba's cache, or None when it
    is cached already."""
    if world_kernel_cached():
        return None
    if threading.active_count() == 1:
        _init_numba()  # once, here: the children inherit it, and this process needs it too
        parent = os.getpid()
        ready_r, ready_w = os.pipe()
        try:
            helpers = _fork(parent, lambda: compile_helpers(ready_w), close=(ready_r,))
            os.close(ready_w)
            ready_w = -1
            try:
                kernel = _fork(parent, lambda: _compile_after_helpers(ready_r))
            except BaseException:
                _Children(pids=[helpers]).kill()
                raise
        finally:
            for fd in (ready_r, ready_w):
                if fd >= 0:
                    os.close(fd)
        return _Children(pids=[helpers, kernel])
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH")) if p)
    return _Children(proc=subprocess.Popen(
        [sys.executable, "-m", "drivers.sim.kernels"], env=env, stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))


class CompiledAside:
    """The world kernel compiled in child processes from construction on; ``close`` (or
    leaving the ``with`` block) waits for them, or stops them first (``stop``, or the
    block raised)."""

    def __init__(self) -> None:
        self._child = start_world_compile()

    def __enter__(self) -> CompiledAside:
        return self

    def __exit__(self, exc_type: object, *_: object) -> None:
        self.close(stop=exc_type is not None)

    @property
    def compiling(self) -> bool:
        """True while children compile the world kernel (started and not yet waited for)."""
        return self._child is not None

    def behind(self, job: Callable[[], None]) -> None:
        """Run ``job`` (this process's own compiles) behind the children: while they
        compile, in a thread of lower CPU priority, so that the world kernel, the longest
        compile and the first run's critical path, keeps a core of a 2-core machine and
        this process takes what is left; at once when nothing compiles aside."""
        if self._child is None or not self._child.forked:
            job()
            return
        failed: list[BaseException] = []

        def run() -> None:
            try:
                os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), BEHIND_NICE)
            except OSError:  # not Linux, or not allowed: the same compile, unordered
                pass
            try:
                job()
            except BaseException as exc:  # noqa: BLE001 - raised again in the caller
                failed.append(exc)

        thread = threading.Thread(target=run, name="compile-behind", daemon=True)
        thread.start()
        while thread.is_alive():  # a short join, so a signal's handler runs meanwhile
            thread.join(0.05)
        if failed:
            raise failed[0]

    def close(self, stop: bool = False) -> None:
        child, self._child = self._child, None
        if child is not None:
            if stop:
                child.kill()
            child.wait()


def load_encoder(protocol: str) -> None:
    """Load (or compile) the compiled part of the wire emulator's frame encoder."""
    if protocol == "kvh1750":
        from drivers.imu.kvh1750 import Encoder

        Encoder(200.0).encode(np.zeros((0, 3)), np.zeros((0, 3)))
    elif protocol == "can-imu":
        from drivers.imu.can_imu_codec import Encoder as CanEncoder

        CanEncoder().encode_frames(np.zeros((0, 3)), np.zeros((0, 3)))


def main() -> None:
    """The child: compile the world kernel as a run's first step does."""
    from drivers.sim.scenario import SimSettings
    from drivers.sim.world import World

    World(SimSettings.from_config(None)).step(0)


if __name__ == "__main__":
    main()

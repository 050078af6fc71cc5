"""The compiled kernels of a simulated run, ready before any simulated device serves.

On a cold numba cache the world kernel (``_world_loop._run``) is the longest compile of
a run, and numba's type inference holds the GIL while it compiles. ``CompiledAside``
compiles it in a child process that writes numba's on-disk cache, while this process
loads or compiles the other kernels of the run (the IMU decoder's, the encoder's); on
leaving, it waits for the child, so the first call of the kernel, in this process or
another, is a cache load. On a warm cache no child starts.

The child is a fork of this process when it runs no other thread (no second interpreter
start-up, numba already imported), else ``python -m drivers.sim.kernels``. It runs the
same code path as a run (``World.step``), so it compiles the signature the run uses; if
it fails, the first step compiles here as it would without it.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np

from drivers.sim.parent_death import die_with_parent

ROOT = Path(__file__).resolve().parent.parent.parent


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


class _Child:
    """A compiling child process: a fork (pid) or a spawned interpreter (Popen)."""

    def __init__(self, pid: int | None = None, proc: subprocess.Popen | None = None) -> None:
        self.pid, self.proc = pid, proc

    def wait(self) -> int:
        if self.proc is not None:
            return self.proc.wait()
        assert self.pid is not None
        return os.waitstatus_to_exitcode(os.waitpid(self.pid, 0)[1])

    def kill(self) -> None:
        if self.proc is not None:
            self.proc.kill()
        elif self.pid is not None:
            os.kill(self.pid, signal.SIGKILL)


def start_world_compile() -> _Child | None:
    """A child process compiling the world kernel into numba's cache, or None when it
    is cached already."""
    if world_kernel_cached():
        return None
    if threading.active_count() == 1:
        _init_numba()  # once, here: the child inherits it, and this process needs it too
        parent = os.getpid()
        pid = os.fork()
        if pid == 0:  # the child: compile, then leave without running the parent's exits
            code = 1
            try:
                die_with_parent(parent)
                quiet = os.open(os.devnull, os.O_WRONLY)
                os.dup2(quiet, 1)
                os.dup2(quiet, 2)
                main()
                code = 0
            finally:
                os._exit(code)
        return _Child(pid=pid)
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH")) if p)
    return _Child(proc=subprocess.Popen(
        [sys.executable, "-m", "drivers.sim.kernels"], env=env, stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))


class CompiledAside:
    """The world kernel compiled in a child process from construction on; ``close`` (or
    leaving the ``with`` block) waits for it, or stops it first (``stop``, or the block
    raised)."""

    def __init__(self) -> None:
        self._child = start_world_compile()

    def __enter__(self) -> CompiledAside:
        return self

    def __exit__(self, exc_type: object, *_: object) -> None:
        self.close(stop=exc_type is not None)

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

"""The compiled kernels of a simulated run, ready before any simulated device serves.

On a cold numba cache the world kernel (``_world_loop._run``) is the longest compile of
a run, and numba's type inference holds the GIL while it compiles. ``compiled_aside``
compiles it in a child process (``python -m drivers.sim.kernels``) that writes numba's
on-disk cache, while this process loads or compiles the other kernels of the run; on
leaving, it waits for the child, so every later first call of the kernel, in this
process or another, is a cache load. On a warm cache no child starts. The child runs
the same code path as a run (``World.step``), so it compiles the signature the run uses;
if it fails, the first step compiles here as it would without it.

``load_encoder`` loads the wire emulator's frame encoder kernel for a protocol.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np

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


def start_world_compile() -> subprocess.Popen | None:
    """A child process compiling the world kernel into numba's cache, or None when it
    is cached already."""
    if world_kernel_cached():
        return None
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH")) if p)
    return subprocess.Popen([sys.executable, "-m", "drivers.sim.kernels"], env=env,
                            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)


@contextlib.contextmanager
def compiled_aside() -> Iterator[None]:
    """Compile the world kernel in a child process while the body runs; wait for it on
    the way out (stop it if the body raised)."""
    child = start_world_compile()
    ok = False
    try:
        yield
        ok = True
    finally:
        if child is not None:
            if not ok:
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

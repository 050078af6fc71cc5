"""A procedure's first run on hardware compiles its chain before any device opens.

A chain's compiled loops compile when it first calls them. On a simulated run the
lockstep hides that; on hardware, on an empty numba cache, the host would read nothing
for the 10-20 s of the compile, in the middle of the path, while the IMU streams on (a
UART without flow control keeps about 64 KB, 9 s of kvh1750 frames). So a hardware run
whose procedure has not run on this checkout first runs the same procedure, with the same
settings, as a direct simulated run in a child process: its loops are then cached, and
the hardware run only loads them. A marker beside numba's cache records that, for the
kernels' sources as they are (an edit compiles again, and so runs again).
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
KERNEL_SOURCES = ("bench/nav", "drivers/imu")  # where the chains' compiled loops live
TIMEOUT_S = 600.0


def _stamp() -> str:
    """The kernels' sources as numba sees them: each file's name, size and mtime."""
    h = hashlib.sha1()
    for folder in KERNEL_SOURCES:
        for src in sorted((ROOT / folder).glob("*.py")):
            st = src.stat()
            h.update(f"{src.name} {st.st_size} {st.st_mtime_ns}\n".encode())
    return h.hexdigest()


def marker(procedure: str) -> Path:
    """The file that says ``procedure``'s chain is compiled for these sources."""
    cache = os.environ.get("NUMBA_CACHE_DIR")
    folder = Path(cache) if cache else ROOT / "bench" / "nav" / "__pycache__"
    return folder / f".chain-compiled-{procedure}"


def chain_compiled(procedure: str) -> bool:
    """True when a run of ``procedure`` has compiled its chain for these sources."""
    try:
        return marker(procedure).read_text() == _stamp()
    except OSError:
        return False


def note_compiled(procedure: str) -> None:
    """Record that ``procedure``'s chain is compiled (after a run that processed its path)."""
    try:
        path = marker(procedure)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(_stamp())
    except OSError:  # a read-only checkout: the next hardware run compiles first again
        pass


def compile_chain(procedure: str, config_file: str | None, sets: list[str],
                  quiet: bool) -> None:
    """Run ``procedure`` as a direct simulated run with the same settings, so its chain's
    loops are in numba's cache before the hardware opens; when it fails, say so in one
    line and go on (the hardware run then compiles during its path)."""
    if not quiet:
        print(f"bench: first {procedure} run on this checkout: compiling its chain before "
              "the devices open (a direct simulated run of the same settings; 10-30 s "
              "on an empty numba cache)",
              file=sys.stderr, flush=True)
    args = [sys.executable, "-m", "bench", "run", procedure, "--sim", "-q",
            "--set", "sim.transport=direct"]
    if config_file:
        args += ["--config", config_file]
    for kv in sets:
        args += ["--set", kv]
    with tempfile.TemporaryDirectory(prefix="bench-chain-") as tmp:
        proc = subprocess.Popen([*args, "--out", str(Path(tmp) / "run")],
                                stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE, text=True, cwd=ROOT)
        try:
            _, err = proc.communicate(timeout=TIMEOUT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            err = f"no end within {TIMEOUT_S:g} s"
        except BaseException:  # a signal: the child goes with us
            proc.kill()
            proc.wait()
            raise
    if proc.returncode == 0:
        note_compiled(procedure)
    elif not quiet:
        last = (err.strip().splitlines() or ["no message"])[-1]
        print(f"bench: the chain's compile run ended with exit {proc.returncode} ({last}); "
              "its loops compile during the path instead", file=sys.stderr, flush=True)

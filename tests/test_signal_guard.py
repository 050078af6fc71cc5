"""The process's signal guard (bench/signals.py) never raises inside Python code that C
called back: a SIGTERM that arrives while numba's compile is in llvmlite's object-cache
hook is held until the hook has returned, then raised, and the compile is whole."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# a fresh (uncached) compile whose object-cache hook receives a SIGTERM and runs Python
# bytecodes before it returns: the guard's handler runs there, inside the callback
_PROBE = """
import os, signal, time
import numba.core.codegen as cg
from bench.signals import PROCESS, Interrupted

hook = cg.CPUCodeLibrary.__dict__["_object_compiled_hook"].__func__
hit = []

def signalled_hook(cls, ll_module, buf):
    if not hit:
        hit.append(True)
        os.kill(os.getpid(), signal.SIGTERM)
        total = 0
        for i in range(20000):
            total += i
    return hook(cls, ll_module, buf)

cg.CPUCodeLibrary._object_compiled_hook = classmethod(signalled_hook)
from numba import njit

PROCESS.install(deferred=False)
PROCESS.enter("compiling")
try:
    @njit(cache=False)
    def twice(v):
        return 2 * v

    twice(21)
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:
        pass
    print("not interrupted")
except Interrupted as exc:
    print(f"{exc} | compiled: {twice(21)} | in the hook: {bool(hit)}")
"""


def test_a_signal_inside_a_native_callback_is_raised_once_it_has_returned():
    p = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True,
                       cwd=ROOT, timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == ("stopped by SIGTERM (phase: compiling) | compiled: 42 | "
                                "in the hook: True"), (p.stdout, p.stderr)
    assert "Exception ignored" not in p.stderr, p.stderr

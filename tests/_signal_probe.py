"""Code for probe processes that signal themselves (tests/test_signal_guard.py,
tests/test_finish_signals.py)."""

# before a probe's set-up: a SIGTERM to this process, the first time only, then Python
# bytecodes in the caller's frame, where the guard's handler runs; and spin(), 5 s of busy
# wait in which the signal must arrive as Interrupted
SIGNAL_ONCE = """
import os, signal, time
hit = []

def spin():
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:
        pass
    print("not interrupted")

def signal_once():
    if not hit:
        hit.append(True)
        os.kill(os.getpid(), signal.SIGTERM)
        total = 0
        for i in range(20000):
            total += i
"""

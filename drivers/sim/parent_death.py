"""A child process of the simulation (the device process, a kernel compile) ends when
the bench does, even on kill -9, so no simulated device or compile outlives its run."""

from __future__ import annotations

import ctypes
import os
import signal

_PR_SET_PDEATHSIG = 1


def die_with_parent(parent_pid: int) -> None:
    """In a forked child: have the kernel send SIGKILL when the thread that forked it
    ends (Linux; elsewhere a no-op), and exit now if ``parent_pid`` is already gone."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL),
                                                0, 0, 0)
    except (OSError, AttributeError):  # not Linux: the caller's other watch still holds
        pass
    if os.getppid() != parent_pid:
        os._exit(1)

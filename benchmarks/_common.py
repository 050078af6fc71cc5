"""What every benchmark reports beside its ratios: the CPU it ran on, and medians of
repeated timings (imported by the scripts of this folder, which run as
``python benchmarks/<name>.py``)."""

from __future__ import annotations

import platform
import statistics
import subprocess
import time
from collections.abc import Callable


def cpu_model() -> str:
    """``lscpu``'s model name, else what ``platform`` knows."""
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=10).stdout
        for line in out.splitlines():
            if line.startswith("Model name"):
                return line.split(":", 1)[1].strip()
    except (OSError, subprocess.SubprocessError):
        pass
    return platform.processor() or "unknown"


def median_s(fn: Callable[[], object], repeats: int = 5) -> float:
    """Median wall seconds of ``repeats`` calls of ``fn``."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)

"""Session set-up: load (or, on a clean clone, compile and cache) the numba kernels once
per machine before any test runs, so the wire-level subprocess tests start from a warm
cache. With pytest-xdist (``-n``) each worker does this: under one file lock until a
warm-up of the same sources has completed (the first compiles, the others wait), then
all at once; the controller, which runs no test, skips it."""

from __future__ import annotations

import fcntl
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import bench  # noqa: F401 - first: the BLAS thread setting precedes numpy, as in `bench`

ROOT = Path(__file__).resolve().parents[1]
# the 19-position calibration with its shortest dwells: its filter's whole compiled loop
SHORT_19POS_SETS = ("procedure.calibration-19pos.first_dwell_s=10",
                    "procedure.calibration-19pos.dwell_s=2")


def _is_xdist_controller(config) -> bool:
    return not hasattr(config, "workerinput") and bool(
        getattr(config.option, "numprocesses", None))


def _warm() -> None:
    from _kernels import load_device_kernels, load_world_kernel
    from _short_selfcal import SHORT_SELFCAL_SETS  # its chain loads every kernel

    from bench.session import kernels_uncompiled, run_session
    from drivers.sim.kernels import CompiledAside

    cold = kernels_uncompiled(ROOT)
    with CompiledAside() as aside:  # on a clean clone: the world kernel in children
        aside.behind(load_device_kernels)
    load_world_kernel()
    # the spin-check's chain has no compiled loop of its own and the above loaded what its
    # hardware runs use: they need no compile run first (test_run_hardware_mode tests one)
    from bench import first_run

    first_run.note_compiled("spin-check")
    if cold:  # a clean clone: compile the two filters' loops too, once, side by side
        with tempfile.TemporaryDirectory(prefix="bench-warm-") as tmp:
            zupt = subprocess.Popen(  # the 19-position filter's, on the other core
                [sys.executable, "-m", "bench", "run", "calibration-19pos", "--sim", "-q",
                 *(f"--set={s}" for s in ("sim.transport=direct", *SHORT_19POS_SETS)),
                 "--out", str(Path(tmp) / "c19")],
                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
            try:
                sets = ["sim.transport=direct", *SHORT_SELFCAL_SETS]
                run_session("self-calibration", Path(tmp) / "run", sets=sets, sim=True,
                            quiet=True)
            finally:
                _, err = zupt.communicate()
            if zupt.returncode != 0:
                raise RuntimeError(f"warm-up calibration-19pos: exit {zupt.returncode}: "
                                   f"{err.decode(errors='replace').strip()}")


def _sources_fingerprint() -> str:
    """Size and modification time of every shipped source file: what a warm-up holds for."""
    rows = []
    for package in ("bench", "drivers", "procedures"):
        for src in sorted((ROOT / package).rglob("*.py")):
            st = src.stat()
            rows.append(f"{src.relative_to(ROOT)} {st.st_size} {st.st_mtime_ns}")
    return "\n".join(rows)


def pytest_sessionstart(session) -> None:
    """Warm up under the lock while the cache may lack a kernel (the first worker
    compiles, the others wait for it); once a warm-up of these sources has completed,
    every worker loads at once."""
    if _is_xdist_controller(session.config):
        return
    lock_dir = ROOT / "bench" / "nav" / "__pycache__"
    lock_dir.mkdir(exist_ok=True)
    done, sources = lock_dir / ".tests-warm.done", _sources_fingerprint()

    def warmed() -> bool:
        return done.is_file() and done.read_text() == sources

    if warmed():
        _warm()
        return
    with open(lock_dir / ".tests-warm.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            if warmed():  # another worker compiled while this one waited: load at once
                fcntl.flock(lock, fcntl.LOCK_UN)
                _warm()
                return
            _warm()
            tmp = done.with_suffix(f".{os.getpid()}")
            tmp.write_text(sources)
            os.replace(tmp, done)
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


# the modules of the longest tests (20-40 s each on a quiet 2-core machine): handed out first
LONGEST_FIRST = ("test_sim_under_load.py", "test_signals.py", "test_run_hardware_mode.py",
                 "test_self_calibration_mc.py", "test_every_procedure_wire.py")


def pytest_xdist_auto_num_workers(config) -> int:
    """``-n auto``: two workers more than the cores. About half of the suite's wall time
    is devices pacing in real time (served IMUs, CAN streams, signal moments), when a
    worker holds no core."""
    return len(os.sched_getaffinity(0)) + 2


def _order(item) -> tuple[int, int]:
    if item.get_closest_marker("slow") is None:
        return (2, 0)
    name = item.path.name
    return (0, LONGEST_FIRST.index(name)) if name in LONGEST_FIRST else (1, 0)


def pytest_collection_modifyitems(session, config, items) -> None:
    """The long end-to-end tests first, the longest of them before the rest, so the
    workers share them out and finish on the short ones together (stable sort: the order
    within each tier is kept)."""
    items.sort(key=_order)

"""Default simulated self-calibrations through the wire, each run once per test session
and shared read-only by the tests that need one: a quiet reference, and one made on a
busy host (tests/hil/_busy.py). With pytest-xdist the workers share them through a file
lock; a test that needs its own run makes it."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import pytest
from _busy import Busy, bench
from _shared import exclusive, shared_root

SELFCAL = [sys.executable, "-m", "bench", "run", "self-calibration", "--sim", "-q"]


def _shared_run(factory: pytest.TempPathFactory, name: str, busy: bool) -> Path:
    """The directory of the completed shared run ``name``, made now if no worker has."""
    root = shared_root(factory)
    out = root / name
    with exclusive(root, name):
        done = out / "result.json"
        if not (done.exists() and json.loads(done.read_text())["status"] == "completed"):
            shutil.rmtree(out, ignore_errors=True)
            if busy:
                with Busy() as host:
                    bench([*SELFCAL, "--out", str(out)], host, timeout=600)
                (out / "freezes").write_text(str(host.freezes))
            else:
                bench([*SELFCAL, "--out", str(out)], timeout=600)
    return out


@pytest.fixture(scope="session")
def selfcal_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``bench run self-calibration --sim -q`` on a quiet host: its run directory."""
    return _shared_run(tmp_path_factory, "self-calibration", busy=False)


@pytest.fixture(scope="session")
def selfcal_busy_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The same command with busy processes on its core and its device threads frozen
    now and then (``Busy``); the file ``freezes`` in it says how often."""
    return _shared_run(tmp_path_factory, "self-calibration-busy", busy=True)

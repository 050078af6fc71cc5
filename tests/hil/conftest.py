"""A default simulated self-calibration through the wire, run once per test session and
shared read-only by the tests that need one as their quiet reference (with pytest-xdist
the workers share it through a file lock; a test that needs its own run makes it)."""

from __future__ import annotations

import fcntl
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def selfcal_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``bench run self-calibration --sim -q``: the directory of its completed run."""
    uid = os.environ.get("PYTEST_XDIST_TESTRUNUID")
    base = tmp_path_factory.getbasetemp()
    root = base.parent / f"shared-{uid}" if uid else base / "shared"
    root.mkdir(parents=True, exist_ok=True)
    out = root / "self-calibration"
    with open(root / "self-calibration.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        done = out / "result.json"
        if not (done.exists() and json.loads(done.read_text())["status"] == "completed"):
            shutil.rmtree(out, ignore_errors=True)
            p = subprocess.run([sys.executable, "-m", "bench", "run", "self-calibration",
                                "--sim", "-q", "--out", str(out)], capture_output=True,
                               text=True, timeout=600)
            assert p.returncode == 0, p.stderr[-3000:]
    return out

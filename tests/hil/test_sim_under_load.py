"""A simulated run never fails because the host is busy: self-calibration, and a short
navigation trial after the rotation alignment, through the wire, with more busy
processes than the bench has cores and with the bench's device threads (emulators, bus
notifiers) getting no CPU for 0.4-1.2 s at a time while its runner goes on, give
the same bytes and figures as on a quiet machine. In simulation the IMU silence and the
table no-reply checks follow the simulated devices (drivers/sim/lockstep.py,
drivers/replies.py); the fault drills still fire (tests/hil/test_run_faults.py)."""

from __future__ import annotations

import json
import sys
from pathlib import Path as FsPath

import pytest
from _busy import Busy, bench

pytestmark = [pytest.mark.slow, pytest.mark.timeout(1800)]

FIGURES = ("imu", "calibration", "alignment", "compensation", "navigation", "truth")


def result(out: FsPath) -> dict:
    return json.loads((out / "result.json").read_text())


def same_run(a: FsPath, b: FsPath) -> None:
    """The same raw bytes and the same figures, bit for bit."""
    for name in ("imu.bin", "table.log"):
        assert (a / "raw" / name).read_bytes() == (b / "raw" / name).read_bytes(), name
    ra, rb = result(a), result(b)
    assert ra["status"] == rb["status"] == "completed"
    for group in FIGURES:
        assert ra.get(group) == rb.get(group), group


def test_self_calibration_on_a_busy_host_gives_the_quiet_figures(selfcal_run,
                                                                 selfcal_busy_run):
    # both runs are made once per session (tests/hil/conftest.py)
    assert int((selfcal_busy_run / "freezes").read_text()) >= 2
    same_run(selfcal_run, selfcal_busy_run)


def test_nav_trial_after_rotation_alignment_on_a_busy_host_gives_the_quiet_figures(tmp_path):
    # the other path shapes: the rotation-alignment path, then a quarter of the
    # 16-position modulation cycle (the moves of a navigation trial)
    from procedures import modulation

    cycle_s = 16 * (modulation.DEFAULT_DWELL_S + modulation.DEFAULT_TURN_S)
    cmd = [sys.executable, "-m", "bench", "run", "nav-trial", "--sim", "-q",
           "--set", "procedure.nav-trial.alignment=rotation-alignment",
           "--set", f"nav.duration_s={cycle_s / 4:g}"]
    bench([*cmd, "--out", str(tmp_path / "quiet")])
    with Busy(seed=12) as busy:
        bench([*cmd, "--out", str(tmp_path / "busy")], busy)
    assert busy.freezes >= 2
    same_run(tmp_path / "quiet", tmp_path / "busy")
    assert result(tmp_path / "busy")["navigation"]["duration_s"] == cycle_s / 4

"""The technician's progress line: on a terminal a live line drawn by rich, in a log
plain lines; both show the phase, IMU time against the total, the ETA and 1-sigmas."""

from __future__ import annotations

import io
import os
import re
import sys

import _forked
import pytest

from bench.progress import Progress, format_line


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_line_format_hand_checked():
    line = format_line("calibration", 123.0, 615.0, 9.4,
                       {"accel_bias_ug": {"x": 0.81234, "y": 1.5}})
    assert line.split() == ["calibration", "123.0/615.0", "s", "20%", "ETA", "9", "s", "1σ",
                            "accel_bias_ug.x", "0.812", "accel_bias_ug.y", "1.5"]


def test_terminal_gets_a_live_line():
    tty = _Tty()
    p = Progress("self-calibration", 615.0, stream=tty)
    assert p._live is not None  # rich drew on the terminal
    p.update(300.0, {"phase": "forward", "sigma": {"gyro_scale_factor_ppm": {"x": 0.05}}})
    p.close()
    out = tty.getvalue()
    assert "self-calibration: forward" in out and "300.0/615.0 s" in out and "ETA" in out
    assert "\x1b[" in out  # cursor control: one line redrawn in place


def test_log_gets_plain_periodic_lines():
    log = io.StringIO()
    p = Progress("nav-trial", 100.0, stream=log, every_s=0.0)
    for t in (10.0, 20.0):
        p.update(t, {"phase": "navigation"})
    p.close()
    lines = log.getvalue().splitlines()
    assert len(lines) == 2 and "\x1b[" not in log.getvalue()
    assert lines[1].startswith("nav-trial: navigation") and "20.0/100.0 s" in lines[1]


def test_a_log_ends_with_the_last_state_even_between_two_prints():
    log = io.StringIO()
    p = Progress("nav-trial", 100.0, stream=log, every_s=3600.0)
    for t in (0.0, 50.0, 100.0):
        p.update(t, {"phase": "navigation"})
    p.close()
    lines = log.getvalue().splitlines()
    assert len(lines) == 2 and "0.0/100.0 s" in lines[0]
    assert "100.0/100.0 s" in lines[1] and "100%" in lines[1]


@pytest.mark.slow
def test_bench_run_on_a_real_pty_draws_the_progress_line(tmp_path):
    """`bench run` with its stdout on a pty (as in a technician's terminal)."""
    master, slave = os.openpty()
    proc = _forked.Popen([sys.executable, "-m", "bench", "run", "spin-check", "--sim",
                          "--set", "sim.transport=direct", "--out", str(tmp_path / "r")],
                         stdout=slave, stderr=slave, close_fds=True)
    os.close(slave)
    chunks = []
    while True:
        try:
            data = os.read(master, 65536)
        except OSError:
            break
        if not data:
            break
        chunks.append(data)
    assert proc.wait(timeout=120) == 0
    os.close(master)
    out = b"".join(chunks).decode("utf-8", "replace")
    assert re.search(r"spin-check: [a-z -]+\s+[\d.]+/11\.0 s", out), out[-500:]
    assert "spin-check completed" in out

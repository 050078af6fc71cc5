"""``bench table`` by hand against a served simulated table (loopback TCP, real time):
motion beyond the limits is refused before anything is sent, and a ``--wait`` that
times out stops the axis before exit 4 (issue 11 item 9)."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import _forked
import pytest
from _cli import one_line_error


@pytest.fixture
def table_url():
    p = _forked.Popen([sys.executable, "-m", "bench", "sim", "serve", "table", "--tcp",
                       "127.0.0.1:0"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                      text=True)
    try:
        url = p.stdout.readline().strip()
        assert url.startswith("socket://"), p.stderr.read() if p.poll() is not None else url
        yield url
    finally:
        p.terminate()
        p.wait(timeout=30)


def table(url: str, *args: str) -> subprocess.CompletedProcess:
    # a generous reply timeout: the served table shares a loaded machine
    return _forked.run([sys.executable, "-m", "bench", "table", *args, "--port", url,
                        "--timeout", "10"],
                       capture_output=True, text=True, timeout=120)


def axis1(url: str) -> dict:
    p = table(url, "status", "--json")
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout)["axes"]["1"]


@pytest.mark.slow
def test_motion_beyond_the_limits_is_refused_with_nothing_sent(table_url):
    one_line_error(table(table_url, "rate", "1", "40"), "40 deg/s", "table.max_rate_deg_s")
    one_line_error(table(table_url, "move", "1", "120", "--set",
                          "table.inner_travel_deg=[-90, 90]"),
                    "120 deg", "[-90, 90]", "table.inner_travel_deg")
    one_line_error(table(table_url, "moveby", "1", "-100", "--set",
                          "table.inner_travel_deg=[-90, 90]"), "-100 deg")
    one_line_error(table(table_url, "move", "1", "10", "--wait", "-1"), "--wait")
    st = axis1(table_url)
    assert st["position_deg"] == 0.0 and st["rate_deg_s"] == 0.0 and st["mode"] != "Rate"
    # within the limits the same commands go out
    assert table(table_url, "rate", "1", "20").returncode == 0
    assert table(table_url, "stop", "1").returncode == 0


@pytest.mark.slow
def test_a_wait_that_times_out_stops_the_axis_before_exit_4(table_url):
    """A move of 3000 deg at 30 deg/s takes 101 s; a 0.5 s wait times out. The axis must
    be brought to rest at once, not left to run on."""
    p = table(table_url, "move", "1", "3000", "--wait", "0.5")
    assert p.returncode == 4, p.stderr
    assert "not settled" in p.stderr and "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1
    deadline = time.monotonic() + 20.0  # the stop decelerates at 30 deg/s^2: 1 s
    st = axis1(table_url)
    while st["state"] == "Moving" and time.monotonic() < deadline:
        st = axis1(table_url)
    assert st["state"] == "Stopped" and st["rate_deg_s"] == 0.0, st
    assert st["position_deg"] < 1500.0  # far short of the target: it did not run on
    time.sleep(0.5)
    assert axis1(table_url)["position_deg"] == st["position_deg"]  # at rest, and stays


@pytest.mark.slow
def test_watchdog_test_commissions_the_host_watchdog(table_url):
    """``bench table watchdog-test``: the axis turns, the bench falls silent, the table
    stops by itself and its fault is cleared (exit 0); a controller that cannot arm it,
    or a watchdog of 0, is one line."""
    p = table(table_url, "watchdog-test", "inner", "--watchdog", "1", "--json")
    assert p.returncode == 0, p.stderr
    report = json.loads(p.stdout)
    assert report["passed"] and report["faults_cleared_on_axes"] == [1, 2]
    assert 0.0 < report["fault_s"] <= 1.0 + 1.0  # the watchdog time from the last line
    assert report["at_rest_s"] - report["fault_s"] >= report["ramp_s"] - 0.1  # a ramp
    st = axis1(table_url)
    assert (st["state"], st["fault_code"], st["rate_deg_s"]) == ("Stopped", 0, 0.0)
    one_line_error(table(table_url, "watchdog-test", "1", "--set", "table.watchdog_s=0"),
                   "watchdog time is 0", "--watchdog")
    one_line_error(table(table_url, "watchdog-test", "1", "--watchdog", "0.2"),
                   "watchdog_s = 0.2", "0.5 to 60")

"""`bench table` end to end: a `python -m bench table ...` subprocess talks over real
loopback TCP to the simulated scpi-table controller (in this process, its world stepped
in real time). Checks the output, the one-line errors and the exit codes of cli.md."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import _forked
import pytest
from _cli import one_line_error

from drivers.sim.table_common import TableFaults, WorldClock
from drivers.sim.table_scpi import ScpiTableServer
from drivers.sim.world import World

pytestmark = pytest.mark.slow  # end-to-end procedure runs: the full tier

ENV = {**os.environ, "PYTHONWARNINGS": "ignore"}


def bench(*args: str, timeout_s: float = 30.0) -> subprocess.CompletedProcess:
    return _forked.run([sys.executable, "-m", "bench", "table", *args], env=ENV,
                       capture_output=True, text=True, timeout=timeout_s)


@pytest.fixture(scope="module")
def live_table():
    world = World()
    server = ScpiTableServer(world).start()
    clock = WorldClock(world, world.rate_hz, on_tick=server.responder.tick).start()
    yield world, server.url
    clock.stop()
    server.close()


def test_move_status_and_refusal(live_table):
    world, url = live_table
    proc = bench("move", "inner", "6", "--wait", "5", "--json", "--port", url)
    assert proc.returncode == 0, proc.stderr
    axes = json.loads(proc.stdout)["axes"]
    assert axes["1"]["position_deg"] == 6.0 and axes["1"]["state"] == "InPosition"
    assert world.axis_status(1).position_deg == 6.0  # the world really turned

    proc = bench("status", "--port", url)
    assert proc.returncode == 0
    assert proc.stdout.splitlines()[0].startswith("axis 1 (inner): 6.0000 deg")

    proc = bench("rate", "1", "45", "--port", url)  # beyond the 30 deg/s limit
    assert proc.returncode == 2                     # refused before anything is sent
    err = one_line_error(proc, code=None)
    assert "45" in err and "rate limit" in err
    assert world.axis_status(1).rate_deg_s == 0.0  # refused, not clipped to 30

    proc = bench("estop", "--port", url)
    assert (proc.returncode, proc.stdout.strip()) == (0, "OK")
    assert world.axis_status(2).interlock == "Open"
    proc = bench("home", "--wait", "5", "--port", url)  # re-enables, back to 0
    assert proc.returncode == 0, proc.stderr
    assert world.axis_status(1).position_deg == 0.0


def test_silent_table_is_a_timeout_fault():
    world = World()
    with ScpiTableServer(world, faults=TableFaults(no_reply_after_commands=0)) as server:
        proc = bench("idn", "--timeout", "0.3", "--port", server.url)
    assert proc.returncode == 4
    err = one_line_error(proc, code=None)
    assert "did not reply to '*IDN?' within 0.3 s" in err and server.url in err


@pytest.mark.parametrize("args, code, expect", [
    (("status", "--port", "socket://127.0.0.1:1"), 4, "socket://127.0.0.1:1"),
    (("status", "--port", "/dev/no-such-table"), 4, "/dev/no-such-table"),
    (("status", "--port", "bogus://x"), 2, "bogus://x"),
    (("status", "--port", "can://virtual"), 2, "can://<interface>/<channel>"),
    (("status", "--port", "can://virtual/nobody", "--timeout", "0.2"), 4,
     "node 1 on 'can://virtual/nobody' did not answer"),
    (("status", "--protocol", "acutrol", "--port", "socket://127.0.0.1:1"), 2, "acutrol"),
    (("move", "3", "10", "--port", "socket://127.0.0.1:1"), 2, "axis '3'"),
    (("status", "--timeout", "0", "--port", "socket://127.0.0.1:1"), 2, "--timeout"),
])
def test_bad_input_one_line_and_exit_code(args, code, expect):
    proc = bench(*args)
    assert proc.returncode == code, proc.stderr
    assert "Traceback" not in proc.stderr
    assert expect in proc.stderr.strip().splitlines()[-1]

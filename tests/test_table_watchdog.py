"""The host watchdog of a table: with ``watchdog_s`` set, the table stops by itself
when the bench falls silent (killed, crashed, unplugged), and a bench that closes
normally leaves it as it was.

The simulated tables run against a world that a WorldClock steps at real time, in this
process: CiA 402 drives on a python-can ``virtual`` bus, whose host dies when its
heartbeat stops, and a scpi-table controller on loopback TCP, whose host dies when its
keepalive stops or its socket closes. The cross-process ``kill -9`` is in
tests/hil/test_can_cross_process.py and tests/hil/test_table_wire.py.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Iterator

import pytest

from drivers.errors import TableError, UsageError
from drivers.fdio import close_port
from drivers.sim.scenario import SimSettings
from drivers.sim.table_cia402 import serve_cia402
from drivers.sim.table_common import TableFaults, WorldClock
from drivers.sim.table_scpi import ScpiResponder, ScpiTableServer
from drivers.sim.world import World
from drivers.table.base import HOST_LOST_FAULT, Axis, AxisStatus, Turntable
from drivers.table.cia402 import Cia402Table
from drivers.table.scpi import ScpiTable

pytestmark = pytest.mark.timeout(60)
RATE_DEG_S = 20.0
_CHANNELS = itertools.count()


@pytest.fixture
def served(request: pytest.FixtureRequest) -> Iterator[str]:
    """Simulated drives on a virtual bus of their own, stepped at real time: its URL."""
    faults = getattr(request, "param", None)
    world = _world()
    url = f"can://virtual/watchdog-{next(_CHANNELS)}"
    server = serve_cia402(world, url=url, faults=faults)
    clock = WorldClock(world, world.rate_hz, speed=1.0, on_tick=server.tick).start()
    try:
        yield url
    finally:
        clock.stop()
        server.close()


def _world() -> World:
    return World(SimSettings.from_config({"sim": {"scenario": "paper", "seed": 1}}))


@pytest.fixture
def served_scpi() -> Iterator[str]:
    """A simulated scpi-table controller on loopback TCP, stepped at real time: its URL."""
    world = _world()
    with ScpiTableServer(world) as server:
        clock = WorldClock(world, world.rate_hz, speed=1.0, on_tick=server.tick).start()
        try:
            yield server.url
        finally:
            clock.stop()


def _driver(url: str) -> type[Turntable]:
    return ScpiTable if url.startswith("socket://") else Cia402Table


def _turning(url: str, watchdog_s: float, log: list | None = None) -> Turntable:
    table = _driver(url)(url, watchdog_s=watchdog_s,
                 command_log=None if log is None else lambda *a: log.append(a[:2]))
    table.open()
    table.enable(Axis.INNER)
    table.set_rate(Axis.INNER, RATE_DEG_S)
    return table


def _status_after(url: str, wait_s: float) -> AxisStatus:
    """The inner axis as another host reads it, ``wait_s`` from now."""
    time.sleep(wait_s)
    with _driver(url)(url) as observer:
        return observer.status(Axis.INNER)


def _stopped_by_itself(url: str, within_s: float) -> AxisStatus:
    """The inner axis once it is faulted and at rest (or as it is after ``within_s``)."""
    deadline = time.monotonic() + within_s
    with _driver(url)(url) as observer:
        while True:
            st = observer.status(Axis.INNER)
            if (st.state == "Fault" and st.rate_deg_s == 0.0) or time.monotonic() > deadline:
                return st
            time.sleep(0.05)


def _die(table: Turntable) -> None:
    """The host goes silent as a killed process does: its heartbeat stops, nothing is
    disarmed."""
    assert isinstance(table, Cia402Table)
    assert table._watchdog is not None and table._watchdog._task is not None
    table._watchdog._task.stop()


def test_drives_stop_and_latch_a_fault_when_the_host_heartbeat_stops(served: str) -> None:
    log: list = []
    table = _turning(served, 1.0, log)
    entry = (0x7F << 16) | 1000
    for node in (1, 2):
        assert (f"node {node} write 0x6007:00=1", "OK") in log
        assert (f"node {node} write 0x1016:01={entry}", "OK") in log
    alive = _status_after(served, 1.6)  # 1.6 watchdog times: the heartbeat keeps it on
    assert alive.fault_code == 0 and alive.rate_deg_s == pytest.approx(RATE_DEG_S)
    _die(table)
    # 1 s of silence, then a ramp from 20 deg/s at 30 deg/s^2 (0.67 s)
    gone = _stopped_by_itself(served, 5.0)
    assert gone.state == "Fault" and gone.fault_code == HOST_LOST_FAULT
    assert gone.rate_deg_s == 0.0
    later = _status_after(served, 0.5)
    assert later.position_deg == gone.position_deg  # at rest, held
    with Cia402Table(served) as host:  # a human resets it; then it runs again
        host.reset_fault(Axis.INNER)
        host.set_rate(Axis.INNER, 5.0)
        time.sleep(0.3)
        assert host.status(Axis.INNER).state == "Moving"
        host.stop(Axis.INNER)
    assert table._net is not None
    table._net.disconnect()  # the dead host's bus, closed as its process's end would
    table._net = None


def test_without_the_watchdog_the_table_turns_on_after_the_host(served: str) -> None:
    table = _turning(served, 0.0)
    assert isinstance(table, Cia402Table)
    assert table._watchdog is not None and table._watchdog._task is None  # nothing armed
    table._net.disconnect()  # the host is gone without a word
    table._net = None
    after = _status_after(served, 1.5)
    assert after.state == "Moving" and after.rate_deg_s == pytest.approx(RATE_DEG_S)


@pytest.mark.parametrize("fixture", ["served", "served_scpi"])
def test_a_normal_close_disarms_the_watchdog(fixture: str,
                                             request: pytest.FixtureRequest) -> None:
    url = request.getfixturevalue(fixture)
    log: list = []
    table = _turning(url, 1.0, log)
    table.stop(Axis.INNER)
    table.close()
    disarmed = ([(":watchdog 0", "OK")] if fixture == "served_scpi" else
                [(f"node {n} write 0x1016:01=0", "OK") for n in (1, 2)])
    assert all(d in log for d in disarmed) and log[-1] in disarmed
    after = _status_after(url, 1.5)
    assert after.fault_code == 0 and after.state != "Fault"


@pytest.mark.parametrize("served", [TableFaults(refuse_commands=("0x1016",))],
                         indirect=True)
def test_a_drive_without_a_heartbeat_consumer_is_one_clear_error(served: str) -> None:
    with pytest.raises(TableError) as err:
        Cia402Table(served, watchdog_s=1.0).open()
    text = str(err.value)
    assert "0x1016" in text and "table.watchdog_s = 0" in text and "\n" not in text


def test_a_controller_without_the_watchdog_command_is_one_clear_error() -> None:
    world = _world()
    with ScpiTableServer(world, faults=TableFaults(refuse_commands=(":watchdog",),
                                                    refuse_code=1)) as server:
        with pytest.raises(TableError) as err:
            ScpiTable(server.url, watchdog_s=1.0).open()
    text = str(err.value)
    assert "ERR 1" in text and "table.watchdog_s = 0" in text and "\n" not in text


@pytest.mark.parametrize("bad", [0.4, -1.0, 70.0])
def test_a_watchdog_time_out_of_range_is_refused(bad: float) -> None:
    with pytest.raises(UsageError, match="watchdog_s"):
        Cia402Table("can://virtual/none", watchdog_s=bad)


def test_scpi_keepalive_holds_the_table_and_a_silent_host_stops_it(served_scpi: str) -> None:
    log: list = []
    table = _turning(served_scpi, 1.0, log)
    assert (":watchdog 1", "OK") in log
    alive = _status_after(served_scpi, 1.6)  # the run says nothing: the keepalive does
    assert alive.fault_code == 0 and alive.rate_deg_s == pytest.approx(RATE_DEG_S)
    assert (":watchdog?", "1") in log
    assert isinstance(table, ScpiTable) and table._keepalive is not None
    table._keepalive.stop(2.0)  # the host hangs: its socket stays open, it says nothing
    gone = _stopped_by_itself(served_scpi, 5.0)  # another host's lines do not feed it
    assert gone.state == "Fault" and gone.fault_code == HOST_LOST_FAULT
    assert gone.rate_deg_s == 0.0
    with ScpiTable(served_scpi) as host:  # a human resets it; then it runs again
        host.reset_fault(Axis.INNER)
        host.enable(Axis.INNER)
        host.set_rate(Axis.INNER, 5.0)
        assert host.status(Axis.INNER).state == "Moving"
        host.stop(Axis.INNER)


@pytest.mark.parametrize("watchdog_s", [5.0, 0.0])
def test_scpi_host_whose_socket_closes(served_scpi: str, watchdog_s: float) -> None:
    """The socket closes without a word, as the kernel closes a killed host's: armed (for
    5 s), the table stops at once; not armed, it turns on."""
    table = _turning(served_scpi, watchdog_s)
    assert isinstance(table, ScpiTable) and table._port.ser is not None
    if table._keepalive is not None:
        table._keepalive.stop(2.0)
    close_port(table._port.ser)
    table._port.ser = None
    after = _status_after(served_scpi, 1.0)
    if watchdog_s:
        assert after.state == "Fault" and after.fault_code == HOST_LOST_FAULT
    else:
        assert after.state == "Moving" and after.rate_deg_s == pytest.approx(RATE_DEG_S)


def test_scpi_watchdog_command() -> None:
    responder = ScpiResponder(_world())
    assert responder.handle_line(":watchdog?") == "0"
    for bad in ("0.4", "61", "abc", "nan", ""):
        assert responder.handle_line(f":watchdog {bad}".strip()).startswith("ERR 2")
    assert responder.handle_line(":watchdog 2.5") == "OK"
    assert responder.handle_line(":watchdog?") == "2.5"
    assert responder.handle_line(":watchdog 0") == "OK"
    assert responder.handle_line(":watchdog?") == "0"

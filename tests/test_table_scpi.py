"""scpi-table driver against the simulated controller over real loopback TCP (and a pty).

Motion is checked against bench.nav.trapezoid (an independent rest-to-rest profile) and
hand-computed durations. The test steps the world itself, so every status sample has an
exact world time; the real-time WorldClock is used where wall time matters (timeouts).
"""

from __future__ import annotations

import dataclasses
import socket
import threading
import time

import numpy as np
import pytest
from _table_checks import check_stop_decelerates, check_trapezoid_move, step_to

from bench.nav.trapezoid import move_profile
from drivers.errors import (
    DeviceNotFound,
    DeviceTimeout,
    InterlockOpen,
    LimitExceeded,
    TableError,
    UsageError,
)
from drivers.sim.scenario import SimSettings
from drivers.sim.table_common import TableFaults, WorldClock
from drivers.sim.table_scpi import ScpiPtyServer, ScpiTableServer, serve_scpi
from drivers.sim.world import World
from drivers.table import open_table
from drivers.table.base import Axis, AxisLimits
from drivers.table.scpi import ScpiTable

TOL_DEG = 2e-6  # the wire carries 6 decimals


def make_world(travel_deg=None) -> World:
    s = SimSettings.from_config({})
    s = dataclasses.replace(s, table_limits=AxisLimits(30.0, 30.0, travel_deg))
    return World(s)


@pytest.fixture
def rig():
    """(world, server, driver) on loopback TCP; the test steps the world."""
    world = make_world(travel_deg=None)
    server = ScpiTableServer(world).start()
    log: list[tuple[str, str]] = []
    table = ScpiTable(server.url, command_log=lambda s, r: log.append((s, r)))
    table.open()
    table.log = log
    yield world, server, table
    table.close()
    server.close()


def test_trapezoidal_move_follows_profile_at_limits(rig):
    world, _, table = rig
    check_trapezoid_move(world, table, TOL_DEG, every_s=0.1)


def test_position_rate_is_two_queries_and_agrees_with_status(rig):
    world, _, table = rig
    table.enable(Axis.INNER)
    table.set_limits(Axis.INNER, 20.0, 25.0)
    table.move_by(Axis.INNER, 30.0)
    step_to(world, world.time_s + 1.0)
    n = len(table.log)
    position, rate = table.position_rate(Axis.INNER)
    sent = [cmd for cmd, _ in table.log[n:]]
    assert sent == [":read:position? 1", ":read:rate? 1"]
    st = table.status(Axis.INNER)  # same world time: the same reading
    assert (position, rate) == (st.position_deg, st.rate_deg_s)
    ref_p, ref_v = move_profile(np.array([1.0]), 30.0, 20.0, 25.0)
    assert position == pytest.approx(ref_p[0], abs=TOL_DEG)
    assert rate == pytest.approx(ref_v[0], abs=TOL_DEG)


def test_short_move_is_triangular(rig):
    world, _, table = rig
    table.enable(Axis.OUTER)
    table.set_limits(Axis.OUTER, 20.0, 25.0)
    t0 = world.time_s
    table.move_to(Axis.OUTER, -4.0)
    # hand: 4 deg < 16 deg of ramps: triangle, 2 sqrt(4/25) = 0.8 s, peak 10 deg/s at 0.4 s
    step_to(world, t0 + 0.4)
    st = table.status(Axis.OUTER)
    assert st.rate_deg_s == pytest.approx(-10.0, abs=TOL_DEG)
    assert st.position_deg == pytest.approx(-2.0, abs=TOL_DEG)
    step_to(world, t0 + 0.795)
    assert table.status(Axis.OUTER).state == "Moving"
    step_to(world, t0 + 0.8)
    assert table.status(Axis.OUTER).state == "InPosition"


def test_720_deg_turn_is_unwrapped(rig):
    world, _, table = rig
    table.enable(Axis.INNER)
    t0 = world.time_s
    table.move_by(Axis.INNER, 720.0)
    step_to(world, t0 + 720.0 / 30.0 + 1.0)  # 25 s at 30 deg/s, 30 deg/s^2
    assert table.status(Axis.INNER).position_deg == 720.0


def test_beyond_limit_refused_never_clipped():
    world = make_world(travel_deg=(-90.0, 90.0))
    with ScpiTableServer(world) as server, ScpiTable(server.url) as table:
        table.enable(Axis.OUTER)
        with pytest.raises(LimitExceeded, match=r"demand:position 2,120.*ERR 4"):
            table.move_to(Axis.OUTER, 120.0)
        with pytest.raises(LimitExceeded, match="ERR 4"):
            table.set_limits(Axis.OUTER, 40.0, 10.0)  # beyond the 30 deg/s hardware limit
        table.move_to(Axis.OUTER, 90.0)  # at the stop: allowed
        step_to(world, world.time_s + 10.0)
        st = table.status(Axis.OUTER)
        assert st.position_deg == 90.0
        with pytest.raises(LimitExceeded):
            table.move_by(Axis.OUTER, 0.5)
        step_to(world, world.time_s + 1.0)
        assert table.status(Axis.OUTER).position_deg == 90.0  # not clipped, not moved
        table.set_rate(Axis.OUTER, 0.0)  # rate mode exists, but the axis has stops
        with pytest.raises(LimitExceeded):
            table.set_rate(Axis.OUTER, 5.0)
    with ScpiTableServer(make_world()) as server, ScpiTable(server.url) as table:
        table.enable(Axis.INNER)
        with pytest.raises(LimitExceeded, match=r"demand:rate 1,30.5.*ERR 4"):
            table.set_rate(Axis.INNER, 30.5)
        assert table.status(Axis.INNER).rate_deg_s == 0.0


def test_stop_decelerates_and_estop_stops_at_once(rig):
    world, _, table = rig
    check_stop_decelerates(world, table, TOL_DEG, at_s=(0.25, 0.5, 0.75))
    table.set_rate(Axis.INNER, 15.0)
    step_to(world, world.time_s + 1.0)
    assert table.status(Axis.INNER).rate_deg_s == 15.0
    table.estop()  # no stepping: the rate is zero at the same instant
    for axis in (Axis.INNER, Axis.OUTER):
        st = table.status(axis)
        assert st.rate_deg_s == 0.0 and st.interlock == "Open"
    p = table.status(Axis.INNER).position_deg
    step_to(world, world.time_s + 0.5)
    assert table.status(Axis.INNER).position_deg == p
    with pytest.raises(InterlockOpen, match="ERR 3"):
        table.move_to(Axis.INNER, 0.0)
    table.enable(Axis.INNER)
    table.move_to(Axis.INNER, 0.0)


def test_a_requested_reading_is_read_later_and_never_taken_for_another_reply(rig):
    world, _, table = rig
    table.enable(Axis.INNER)
    table.move_by(Axis.INNER, 30.0)
    step_to(world, world.time_s + 0.5)
    n = len(table.log)
    readings = table.request_position_rate([Axis.INNER, Axis.OUTER])  # sent, not read
    assert table.log[n:] == []
    (p1, v1), (p2, v2) = readings()
    assert [cmd for cmd, _ in table.log[n:]] == [":read:position? 1", ":read:rate? 1",
                                                 ":read:position? 2", ":read:rate? 2"]
    ref_p, ref_v = move_profile(np.array([0.5]), 30.0, 30.0, 30.0)
    assert (p1, v1) == (pytest.approx(ref_p[0], abs=TOL_DEG),
                        pytest.approx(ref_v[0], abs=TOL_DEG))
    assert (p2, v2) == (0.0, 0.0)
    # another exchange before the reading is asked for: its replies are read first
    later = table.request_position_rate([Axis.INNER])
    assert table.query(":mode? 1") == "Position"
    assert later() == [table.position_rate(Axis.INNER)]  # the world did not move


def test_a_requested_reading_keeps_its_timeout_for_when_it_is_asked_for():
    world = make_world()
    with ScpiTableServer(world, faults=TableFaults(no_reply_after_commands=1)) as server:
        log: list[tuple[str, str]] = []
        with ScpiTable(server.url, timeout_s=0.2,
                       command_log=lambda s, r: log.append((s, r))) as table:
            readings = table.request_position_rate([Axis.INNER])  # the 2nd line: silent
            with pytest.raises(DeviceTimeout, match="did not reply to '\\*IDN\\?'"):
                table.idn()  # settles the reading first: its timeout, kept for it
            assert log == [(":read:position? 1", "0.000000"), (":read:rate? 1", "TIMEOUT"),
                           ("*IDN?", "TIMEOUT")]
            with pytest.raises(DeviceTimeout, match="':read:rate\\? 1'"):
                readings()


def test_silent_table_times_out_within_default_timeout():
    world = make_world()
    faults = TableFaults(no_reply_after_commands=2)
    with ScpiTableServer(world, faults=faults) as server:
        log = []
        table = ScpiTable(server.url, command_log=lambda s, r: log.append((s, r)))
        with table:
            assert table.timeout_s == 1.0
            table.idn()
            assert table.query(":mode? 1") == "Position"
            t0 = time.monotonic()
            with pytest.raises(DeviceTimeout) as exc:
                table.stop(Axis.INNER)
            elapsed = time.monotonic() - t0
    assert 0.95 <= elapsed < 1.5
    assert server.url in str(exc.value) and ":stop 1" in str(exc.value)
    assert "\n" not in str(exc.value)
    assert log[-1] == (":stop 1", "TIMEOUT")


def test_silent_from_world_time_with_real_time_clock():
    world = make_world()
    faults = TableFaults(no_reply_from_s=0.3)
    with ScpiTableServer(world, faults=faults) as server, \
            ScpiTable(server.url, timeout_s=0.25) as table:
        table.enable(Axis.INNER)
        with WorldClock(world, world.rate_hz, speed=1.0):
            time.sleep(0.4)
            t0 = time.monotonic()
            with pytest.raises(DeviceTimeout, match="did not reply"):
                table.status(Axis.INNER)
            assert time.monotonic() - t0 < 0.5


def test_err_replies_map_to_errors(rig):
    world, _, table = rig
    with pytest.raises(TableError, match="ERR 1") as exc:
        table.query(":bogus 1")
    assert exc.value.code == 1
    with pytest.raises(TableError, match="ERR 2") as exc:
        table.query(":demand:position 3,10")
    assert exc.value.code == 2
    with pytest.raises(TableError, match="ERR 2"):
        table.query(":demand:position 1,abc")
    table.query(":interlock:open 1")
    with pytest.raises(InterlockOpen, match="ERR 3"):
        table.move_to(Axis.INNER, 5.0)


def test_fault_latch_interlock_trip_and_refusal():
    world = make_world()
    faults = TableFaults(fault_at_s=0.1, fault_axis=1, fault_code=7,
                         interlock_trip_at_s=0.2, interlock_trip_axis=2,
                         refuse_commands=(":limit:acc",), refuse_code=3)
    with ScpiTableServer(world, faults=faults) as server, ScpiTable(server.url) as table:
        for axis in Axis:
            table.enable(axis)
        table.move_by(Axis.INNER, 90.0)
        step_to(world, 0.5)
        server.responder.tick()
        st = table.status(Axis.INNER)
        assert (st.state, st.fault_code, st.interlock) == ("Fault", 7, "Fault")
        assert table.query(":read:status? 1") == "Fault:7"
        assert st.rate_deg_s == 0.0  # a fault stops at once
        with pytest.raises(TableError, match="ERR 5") as exc:
            table.move_by(Axis.INNER, 1.0)
        assert exc.value.code == 5
        with pytest.raises(TableError, match="ERR 5"):
            table.enable(Axis.INNER)
        table.reset_fault(Axis.INNER)
        table.enable(Axis.INNER)
        table.move_by(Axis.INNER, 1.0)
        assert table.status(Axis.OUTER).interlock == "Open"
        with pytest.raises(InterlockOpen):
            table.move_to(Axis.OUTER, 1.0)
        with pytest.raises(InterlockOpen, match=r":limit:acc 1,10.*refused"):
            table.set_limits(Axis.INNER, 10.0, 10.0)


def test_wire_bytes_by_hand():
    """The exact bytes of a command line, as read by a bare socket peer."""
    listener = socket.create_server(("127.0.0.1", 0))
    port = listener.getsockname()[1]
    got = bytearray()

    def peer():
        conn, _ = listener.accept()
        with conn:
            while got.count(b"\n") < 3:
                chunk = conn.recv(100)
                if not chunk:
                    return
                got.extend(chunk)
                conn.sendall(b"OK\n" * chunk.count(b"\n"))
    thread = threading.Thread(target=peer, daemon=True)
    thread.start()
    with ScpiTable(f"socket://127.0.0.1:{port}") as table:
        table.move_by(Axis.INNER, 720)
        table.stop(Axis.OUTER)
    thread.join(2)
    listener.close()
    assert bytes(got) == b":mode:position 1\n:demand:delta 1,720.000000\n:stop 2\n"


def test_emulator_answers_each_line_of_one_packet():
    world = make_world()
    with ScpiTableServer(world) as server, socket.create_connection(
            (server.host, server.port), timeout=2) as s:
        s.sendall(b"*IDN?\n:read:position? 2\n:limit? 1\n")
        data = b""
        while data.count(b"\n") < 3:
            data += s.recv(200)
    assert data == b"rins-bench,SIM-SCPI-TABLE,0,1.0\n0.000000\n30.000000,30.000000\n"


def test_pty_variant():
    world = make_world()
    with ScpiPtyServer(world) as server, ScpiTable(server.url) as table:
        assert table.idn().startswith("rins-bench")
        table.enable(Axis.INNER)
        table.move_to(Axis.INNER, 3.0)
        step_to(world, 2.0)
        assert table.status(Axis.INNER).position_deg == 3.0


def test_open_table_and_bad_ports():
    with pytest.raises(UsageError, match=r"unknown table protocol 'acutrol'.*scpi-table, cia402"):
        open_table("acutrol", "socket://127.0.0.1:9888")
    with pytest.raises(DeviceNotFound, match="socket://127.0.0.1:1"):
        open_table("scpi-table", "socket://127.0.0.1:1").open()
    with pytest.raises(DeviceNotFound, match="/dev/no-such-table"):
        ScpiTable("/dev/no-such-table").open()
    with pytest.raises(UsageError, match="table TCP address"):
        serve_scpi(make_world(), tcp="localhost:port")


@pytest.mark.parametrize("garbage", [b"\xfe\x81\xff\x55\x00\x10\n", b"\x55" * 5000])
def test_garbage_in_is_a_protocol_error(garbage):
    """A wrong baud rate or a device that is not a scpi-table: one clear error."""
    from drivers.errors import ProtocolError

    listener = socket.create_server(("127.0.0.1", 0))
    port = listener.getsockname()[1]

    def peer():
        conn, _ = listener.accept()
        with conn:
            conn.recv(100)
            conn.sendall(garbage)
            time.sleep(0.5)
    thread = threading.Thread(target=peer, daemon=True)
    thread.start()
    with ScpiTable(f"socket://127.0.0.1:{port}") as table:
        with pytest.raises(ProtocolError, match=r"non-ASCII|more than 4096 bytes") as exc:
            table.idn()
    assert "'*IDN?'" in str(exc.value)
    thread.join(2)
    listener.close()


def test_timed_interlock_trip_fires_from_the_clock_tick():
    world = make_world()
    with ScpiTableServer(world, faults=TableFaults(interlock_trip_at_s=0.05)) as server:
        with WorldClock(world, world.rate_hz, speed=4.0, on_tick=server.tick):
            time.sleep(0.2)
        assert world.axis_status(1).interlock == "Open"  # no command was sent
        with pytest.raises(UsageError, match=f"127.0.0.1:{server.port}"):
            ScpiTableServer(world, f":{server.port}")


def test_a_simulated_table_that_never_answers_names_the_backstop_it_waited(monkeypatch):
    # a simulated device that neither answers nor says it will not (a frozen device
    # process): the wait ends at the simulation's backstop, and the error says how long
    from drivers import replies

    monkeypatch.setattr(replies, "SIM_BACKSTOP_S", 0.3)

    class Silent:
        def unanswered(self, device: str) -> int:
            return 0

        def pins_commands(self, device: str) -> bool:
            return False

    with socket.create_server(("127.0.0.1", 0)) as listener:  # connects, never answers
        url = f"socket://127.0.0.1:{listener.getsockname()[1]}"
        with ScpiTable(url, timeout_s=2.0, sim_link=Silent()) as table:
            t0 = time.monotonic()
            with pytest.raises(DeviceTimeout, match=r"did not reply to '\*IDN\?' within 0.3 s"):
                table.idn()
            assert time.monotonic() - t0 < 1.5

"""cia402 driver (canopen BaseNode402) against simulated LocalNode drives on the python-can
virtual bus. Motion is checked against bench.nav.trapezoid; frames and statuswords
against CiA 301 / CiA 402 bytes computed by hand. The test steps the world itself."""

from __future__ import annotations

import dataclasses
import itertools
import time

import can
import numpy as np
import pytest
from _table_checks import check_stop_decelerates, check_trapezoid_move, step_to

from bench.nav.trapezoid import move_profile
from drivers.errors import DeviceTimeout, InterlockOpen, LimitExceeded, TableError, UsageError
from drivers.sim.scenario import SimSettings
from drivers.sim.table_cia402 import Cia402TableServer
from drivers.sim.table_common import TableFaults
from drivers.sim.world import World
from drivers.table import open_table
from drivers.table.base import Axis, AxisLimits
from drivers.table.cia402 import Cia402Table

TOL_DEG = 1.5e-4  # 0.0001 deg per count, plus rounding
# where the reply time is not under test: a loaded machine may hold the drive's thread
# for over the driver's default 1 s
PATIENT_S = 10.0
_channels = itertools.count()


def make_world(travel_deg=None) -> World:
    s = SimSettings.from_config({})
    return World(dataclasses.replace(s, table_limits=AxisLimits(30.0, 30.0, travel_deg)))


def channel() -> str:
    return f"can://virtual/cia402-test-{next(_channels)}"


@pytest.fixture
def rig():
    world = make_world()
    url = channel()
    server = Cia402TableServer(world, url).start()
    table = Cia402Table(url, timeout_s=PATIENT_S)
    table.open()
    yield world, server, table
    table.close()
    server.close()


def test_state_machine_reaches_operation_enabled(rig):
    world, _, table = rig
    for axis in Axis:
        assert table.drive_state(axis) == "SWITCH ON DISABLED"
        st = table.status(axis)
        assert (st.interlock, st.mode) == ("Open", "Off")
        table.enable(axis)
        assert table.drive_state(axis) == "OPERATION ENABLED"
        # CiA 402: statusword xxxx xxxx x01x 0111 is OPERATION ENABLED
        assert table._read(axis, 0x6041) & 0x6F == 0x27
        assert table._read(axis, 0x6061) == 1  # profile position
        st = table.status(axis)
        assert (st.interlock, st.mode, st.state) == ("Closed", "Position", "InPosition")
    assert world.axis_status(1).interlock == "Closed"


def test_profile_position_move_follows_trapezoid(rig):
    world, _, table = rig
    check_trapezoid_move(world, table, TOL_DEG, every_s=0.2)
    table.move_to(Axis.INNER, 0.0)  # absolute back
    step_to(world, world.time_s + 2.3)
    assert table.status(Axis.INNER).position_deg == 0.0


def test_position_rate_is_two_sdo_reads_and_agrees_with_status():
    world = make_world()
    url = channel()
    log: list[tuple[str, str]] = []
    with Cia402TableServer(world, url), \
            Cia402Table(url, command_log=lambda c, r: log.append((c, r)),
                        timeout_s=PATIENT_S) as table:
        _position_rate_agrees_with_status(world, table, log)


def _position_rate_agrees_with_status(world, table, log) -> None:
    table.enable(Axis.INNER)
    table.set_limits(Axis.INNER, 20.0, 25.0)
    table.move_by(Axis.INNER, 30.0)
    step_to(world, world.time_s + 1.0)
    n = len(log)
    position, rate = table.position_rate(Axis.INNER)
    assert [cmd for cmd, _ in log[n:]] == ["node 1 read 0x6064:00", "node 1 read 0x606C:00"]
    st = table.status(Axis.INNER)  # same world time: the same reading
    assert (position, rate) == (st.position_deg, st.rate_deg_s)
    ref_p, ref_v = move_profile(np.array([1.0]), 30.0, 20.0, 25.0)
    assert position == pytest.approx(ref_p[0], abs=TOL_DEG)
    assert rate == pytest.approx(ref_v[0], abs=TOL_DEG)


def test_sdo_frames_by_hand(rig):
    world, _, table = rig
    url = table.url
    table.enable(Axis.INNER)
    sniffer = can.Bus(interface="virtual", channel=url.rsplit("/", 1)[1])
    try:
        table.move_to(Axis.INNER, 90.0)
        frames = []
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:
            msg = sniffer.recv(0.05)
            if msg is None:
                break
            frames.append((msg.arbitration_id, bytes(msg.data)))
    finally:
        sniffer.shutdown()
    # 90 deg = 900000 counts = 0x000DBBA0: expedited 4-byte download of 0x607A:00
    assert (0x601, bytes([0x23, 0x7A, 0x60, 0x00, 0xA0, 0xBB, 0x0D, 0x00])) in frames
    assert (0x581, bytes([0x60, 0x7A, 0x60, 0x00, 0, 0, 0, 0])) in frames
    # controlword 0x003F (enable + new set-point + change immediately), then 0x000F
    cw = [d for i, d in frames if i == 0x601 and d[:4] == bytes([0x2B, 0x40, 0x60, 0x00])]
    assert [d[4:6] for d in cw] == [bytes([0x3F, 0x00]), bytes([0x0F, 0x00])]


def test_beyond_limit_refused_never_clipped():
    world = make_world(travel_deg=(-90.0, 90.0))
    url = channel()
    with Cia402TableServer(world, url), Cia402Table(url, timeout_s=PATIENT_S) as table:
        table.enable(Axis.OUTER)
        assert table.limits(Axis.OUTER).travel_deg == (-90.0, 90.0)
        with pytest.raises(LimitExceeded, match=r"0x607A|0x6040"):
            table.move_to(Axis.OUTER, 120.0)
        step_to(world, 1.0)
        assert table.status(Axis.OUTER).position_deg == 0.0
        with pytest.raises(LimitExceeded, match="0x06090030"):
            table.set_limits(Axis.OUTER, 40.0, 10.0)  # beyond the 30 deg/s hardware limit
        table.enable(Axis.INNER)
        with pytest.raises(LimitExceeded, match="0x60FF"):
            table.set_rate(Axis.INNER, 30.5)
        assert table.status(Axis.INNER).rate_deg_s == 0.0


def test_stop_decelerates_and_estop_stops_at_once(rig):
    world, _, table = rig
    check_stop_decelerates(world, table, TOL_DEG, at_s=(0.5,))
    table.set_rate(Axis.INNER, 15.0)  # halt released, rate demand again
    step_to(world, world.time_s + 1.0)
    assert table.status(Axis.INNER).rate_deg_s == 15.0
    table.estop()
    st = table.status(Axis.INNER)
    assert (st.rate_deg_s, st.interlock) == (0.0, "Open")
    assert table.drive_state(Axis.INNER) == "SWITCH ON DISABLED"
    p = st.position_deg
    step_to(world, world.time_s + 0.5)
    assert table.status(Axis.INNER).position_deg == p
    with pytest.raises(InterlockOpen, match="0x08000022"):
        table.move_to(Axis.INNER, 0.0)


def test_fault_then_reset():
    world = make_world()
    url = channel()
    faults = TableFaults(fault_at_s=0.2, fault_axis=2, fault_code=0x8611)
    with Cia402TableServer(world, url, faults=faults) as server, \
            Cia402Table(url, timeout_s=PATIENT_S) as table:
        table.enable(Axis.OUTER)
        table.move_by(Axis.OUTER, 45.0)
        step_to(world, 0.5)
        server.tick()
        st = table.status(Axis.OUTER)
        assert (st.state, st.fault_code, st.rate_deg_s) == ("Fault", 0x8611, 0.0)
        assert table.drive_state(Axis.OUTER) == "FAULT"
        assert table._read(Axis.OUTER, 0x6041) & 0x4F == 0x08  # CiA 402 FAULT
        with pytest.raises(TableError, match="latched fault"):
            table.enable(Axis.OUTER)
        with pytest.raises(TableError):
            table.move_by(Axis.OUTER, 1.0)
        table.reset_fault(Axis.OUTER)
        assert table.drive_state(Axis.OUTER) == "OPERATION ENABLED"
        p = table.status(Axis.OUTER).position_deg
        table.move_to(Axis.OUTER, p + 2.0)
        step_to(world, world.time_s + 2.0)
        assert table.status(Axis.OUTER).position_deg == pytest.approx(p + 2.0, abs=TOL_DEG)


def test_a_requested_reading_is_made_on_a_helper_and_other_exchanges_wait_for_it(rig):
    world, _, table = rig
    log: list[tuple[str, str]] = []
    table.command_log = lambda c, r: log.append((c, r))
    table.enable(Axis.INNER)
    table.move_by(Axis.INNER, 30.0)
    step_to(world, world.time_s + 1.0)
    n = len(log)
    readings = table.request_position_rate([Axis.INNER, Axis.OUTER])
    st = table.status(Axis.INNER)  # waits for the reading's SDOs, then makes its own
    assert [cmd for cmd, _ in log[n:n + 4]] == [
        "node 1 read 0x6064:00", "node 1 read 0x606C:00",
        "node 2 read 0x6064:00", "node 2 read 0x606C:00"]
    (p1, v1), (p2, v2) = readings()
    assert (p1, v1) == (st.position_deg, st.rate_deg_s)
    assert (p2, v2) == (0.0, 0.0)


def test_a_requested_reading_keeps_its_failure_for_when_it_is_asked_for():
    world = make_world()
    url = channel()
    with Cia402TableServer(world, url, faults=TableFaults(no_reply_from_s=0.5)), \
            Cia402Table(url, timeout_s=0.2) as table:
        table.enable(Axis.INNER)
        step_to(world, 0.6)
        readings = table.request_position_rate([Axis.INNER])
        with pytest.raises(DeviceTimeout, match=r"node 1 .*0x6064.* within 0.2 s"):
            readings()
        with pytest.raises(DeviceTimeout):  # the drive is still silent: its own timeout
            table.status(Axis.INNER)


def test_silent_drive_times_out():
    world = make_world()
    url = channel()
    faults = TableFaults(no_reply_from_s=0.5, refuse_commands=("0x6081",), refuse_code=3)
    with Cia402TableServer(world, url, faults=faults), Cia402Table(url) as table:
        assert table.timeout_s == 1.0
        table.enable(Axis.INNER)
        with pytest.raises(InterlockOpen, match="0x6081"):
            table.set_limits(Axis.INNER, 10.0, 10.0)
        step_to(world, 0.6)
        t0 = time.monotonic()
        with pytest.raises(DeviceTimeout, match=r"node 1 .*0x6041.* within 1 s"):
            table.status(Axis.INNER)
        assert 0.95 <= time.monotonic() - t0 < 1.5


def test_no_drive_on_bus_and_bad_urls():
    t0 = time.monotonic()
    with pytest.raises(DeviceTimeout, match="node 1"):
        open_table("cia402", channel(), timeout_s=0.2).open()
    assert time.monotonic() - t0 < 1.0
    with pytest.raises(UsageError, match="can://<interface>/<channel>"):
        Cia402Table("can://virtual")
    with pytest.raises(UsageError):
        Cia402Table("socket://127.0.0.1:1")



def test_each_exchange_is_one_sdo_transfer_on_the_bus():
    """A read or write of one object is one SDO request frame to the drive: the driver
    never reads an object to learn its kind (canopen's ``raw`` is an upload)."""
    world, url = make_world(), channel()
    server = Cia402TableServer(world, url).start()
    logged: list[str] = []
    table = Cia402Table(url, timeout_s=PATIENT_S,
                        command_log=lambda sent, reply, at_s=None: logged.append(sent))
    spy = can.Bus(interface="virtual", channel=url.split("/", 3)[3])
    try:
        table.open()
        table.position_rate(Axis.INNER)  # two reads: position, velocity
        table.status(Axis.OUTER)         # statusword, position, velocity, mode
        requests = []
        while (m := spy.recv(0.5)) is not None:
            if 0x601 <= m.arbitration_id <= 0x67F:  # SDO client -> server
                requests.append(m)
    finally:
        spy.shutdown()
        table.close()
        server.close()
    exchanges = [e for e in logged if " read " in e or " write " in e]
    assert len(exchanges) == 8 and len(requests) == len(exchanges), (requests, exchanges)

"""Pinned table lines (drivers/sim/lockstep_shared.py, ``PinnedCommands``): in a lockstep
run each line the host writes to the simulated scpi-table, and each SDO request frame to
the simulated CiA 402 drives, acts at the host's present when it was asked for, so a
reading still on its way while the host processes on is answered as if the host had
waited for it. Checked against the independent trapezoid profile, against a driver that
reads each reply before it goes on, and in a wire run's recording."""

from __future__ import annotations

import dataclasses
import threading
import time

import numpy as np
import pytest
from _table_checks import TableRows

from bench import settings
from bench.command_log import CommandLog
from bench.hardware.simulated import SimHardware
from bench.nav.trapezoid import move_profile
from bench.runner import Runner
from drivers.errors import DeviceError
from drivers.sim.lockstep import HostClock
from drivers.sim.lockstep_shared import PIN_RING
from drivers.sim.scenario import SimSettings
from drivers.sim.table_cia402 import Cia402TableServer
from drivers.sim.table_common import TableFaults
from drivers.sim.table_scpi import ScpiTableServer
from drivers.sim.world import World
from drivers.table.base import PINNED_READINGS, Axis, AxisLimits
from drivers.table.cia402 import Cia402Table
from drivers.table.scpi import PINNED_BATCH, ScpiTable
from procedures import spin_check

RATE_HZ, LEAD = 200.0, 10
TOL_DEG = 2e-6  # the wire carries 6 decimals


def test_pins_are_taken_in_the_order_sent_and_bounded():
    clock = HostClock(RATE_HZ, lead_samples=LEAD)
    assert not clock.pins_commands("table")  # no table has said it takes them
    clock.honour_pins(True)
    assert clock.pins_commands("table") and not clock.pins_commands("imu")
    clock.begin()
    clock.advance(5)
    clock.pin_commands("table", 2)  # two lines at horizon 15
    clock.advance(7)
    clock.pin_commands("table", 1)  # one at 17
    taken = []
    while (slot := clock.line_pin()) is not None:
        taken.append(slot)
        clock.take_line_pin()
    assert taken == [15, 15, 17]
    clock.take_line_pin()  # nothing left: no effect
    assert clock.line_pin() is None
    clock.pin_commands("table", PIN_RING)
    with pytest.raises(DeviceError, match=f"more than {PIN_RING} command lines"):
        clock.pin_commands("table", 1)


def _world_and_clock() -> tuple[World, HostClock]:
    """A world at 200 Hz (30 deg/s, 30 deg/s^2 axes) on a lockstep clock."""
    s = dataclasses.replace(SimSettings.from_config({}),
                            table_limits=AxisLimits(30.0, 30.0, None))
    world = World(s)
    clock = HostClock(world.rate_hz, lead_samples=LEAD, max_ahead_samples=4000)
    world.attach_host_clock(clock)
    return world, clock


def _rig(faults: TableFaults | None = None, honour: bool = True):
    """The world and clock, its scpi-table on loopback TCP and the driver, logging to a
    stamping CommandLog."""
    world, clock = _world_and_clock()
    server = ScpiTableServer(world, faults=faults).start()
    if not honour:
        clock.honour_pins(False)
    log = CommandLog()
    table = ScpiTable(server.url, command_log=log, sim_link=clock)
    table.open()
    clock.begin()
    return world, clock, server, table, log


def _angle_deg(t_move_s: float) -> float:
    """The trapezoid's angle of a 90 deg turn at 30 deg/s and 30 deg/s^2, t into it."""
    (angle,), _ = move_profile(np.array([t_move_s]), 90.0, 30.0, 30.0)
    return float(angle)


@pytest.mark.parametrize("honour", [True, False])
def test_a_reading_read_by_the_table_after_the_host_went_on_is_answered_at_its_pin(honour):
    world, clock, server, table, _ = _rig(honour=honour)
    try:
        assert table.readings_in_flight == (PINNED_READINGS if honour else 1)
        table.enable(Axis.INNER)
        table.move_by(Axis.INNER, 90.0)  # acts at the horizon: slot 10
        clock.advance(100)  # the host's present: slot 110, 0.5 s into the move
        with server.responder._lock:  # the table reads no line until the host went on
            reading = table.request_position_rate([Axis.INNER], at_s=0.5)
            clock.advance(300)  # slot 310, 1.5 s into the move
        ((angle, _),) = reading()
        # pinned: the table's answer at the present the line went out at; not pinned,
        # at whatever present the table happened to read it (here, a second later)
        expected = _angle_deg(0.5 if honour else 1.5)
        assert angle == pytest.approx(expected, abs=TOL_DEG)
        assert abs(_angle_deg(1.5) - _angle_deg(0.5)) > 20.0  # the two cases differ
    finally:
        table.close()
        server.close()


def _readings(in_flight: bool) -> tuple[list, list]:
    """A turn read every 0.25 s while the host goes on: with the readings on their way
    (``in_flight``: read at the end), or each read before the host goes on."""
    world, clock, server, table, log = _rig()
    values = []
    try:
        table.enable(Axis.INNER)
        table.move_by(Axis.INNER, 90.0)
        pending = []
        for k in range(1, 7):
            clock.advance(50 * k)
            log.t_s = k * 0.25
            pending.append(table.request_position_rate([Axis.INNER, Axis.OUTER], log.t_s))
            if not in_flight:
                values.append(pending.pop()())
        if in_flight:
            assert len(table._in_flight) == 6  # every one still on its way
            assert table.query(":mode? 1") == "Position"  # reads them first, in order
            values = [r() for r in pending]
    finally:
        table.close()
        server.close()
    return values, log.entries


def test_readings_on_their_way_give_the_replies_and_log_of_readings_read_one_by_one():
    (pinned, pinned_log), (one_by_one, log) = _readings(True), _readings(False)
    assert pinned == one_by_one
    # against the trapezoid: each at its own present, 0.25 s apart
    for k, ((inner, _), (outer, _)) in enumerate(pinned, start=1):
        assert inner == pytest.approx(_angle_deg(k * 0.25), abs=TOL_DEG)
        assert outer == 0.0
    readings_log = [e for e in pinned_log if e[1].startswith(":read:")]
    assert readings_log == [e for e in log if e[1].startswith(":read:")]
    # stamped with the IMU time each went out at, not when its reply was read
    assert [t for t, *_ in readings_log] == [k * 0.25 for k in range(1, 7) for _ in range(4)]
    assert pinned_log[-1][1] == ":mode? 1"  # the exchange came after, in the log too


def test_pinned_readings_go_out_together_a_batch_at_a_time():
    world, clock, server, table, _ = _rig()
    try:
        pending = []
        for k in range(1, PINNED_BATCH):
            clock.advance(k)
            pending.append(table.request_position_rate([Axis.INNER], k * 0.005))
        time.sleep(0.2)  # not written yet: the table has read none of their lines
        assert clock.line_pin() == LEAD + 1
        clock.advance(PINNED_BATCH)
        pending.append(table.request_position_rate([Axis.INNER], PINNED_BATCH * 0.005))
        deadline = time.monotonic() + 5.0  # the batch went out in one write
        while clock.line_pin() is not None and time.monotonic() < deadline:
            time.sleep(0.01)
        assert clock.line_pin() is None
        assert [r() for r in pending] == [[(0.0, 0.0)]] * PINNED_BATCH
        unsent = table.request_position_rate([Axis.INNER], 1.0)
        assert clock.line_pin() is not None
        table.close()  # a reading dropped before it went out takes its pins with it
        assert clock.line_pin() is None
        with pytest.raises(DeviceError, match="were not read"):
            unsent()
    finally:
        table.close()
        server.close()


def test_a_table_with_a_drill_armed_takes_no_pins_and_has_one_reading_on_its_way():
    world, clock, server, table, _ = _rig(faults=TableFaults(interlock_trip_at_s=50.0))
    try:
        assert not clock.pins_commands("table") and table.readings_in_flight == 1
        first = table.request_position_rate([Axis.INNER])
        second = table.request_position_rate([Axis.INNER])  # reads the first one first
        assert len(table._in_flight) == 1 and clock.line_pin() is None
        assert first() == second() == [(0.0, 0.0)]
    finally:
        table.close()
        server.close()


def _cia402_rig(url: str):
    """The world and clock, two CiA 402 drives on a virtual CAN bus and the driver."""
    world, clock = _world_and_clock()
    server = Cia402TableServer(world, url=url).start()
    log = CommandLog()
    table = Cia402Table(url, command_log=log, sim_link=clock)
    table.open()
    clock.begin()
    return world, clock, server, table, log


def test_cia402_readings_read_by_the_drives_after_the_host_went_on_are_at_their_pin():
    world, clock, server, table, log = _cia402_rig("can://virtual/pins-cia402")
    try:
        assert table.readings_in_flight == PINNED_READINGS
        table.enable(Axis.INNER)
        table.set_limits(Axis.INNER, 30.0, 30.0)
        table.move_by(Axis.INNER, 90.0)  # acts at the horizon: slot 10
        assert table.request_position_rate([Axis.INNER], 0.0)() == [(0.0, 0.0)]
        gate = threading.Event()  # the helper is busy: the reads wait their turn
        table._helper.submit(gate.wait)
        pending = []
        for k in (100, 200, 300):  # 0.5, 1.0 and 1.5 s into the turn
            clock.advance(k)
            log.t_s = k / RATE_HZ
            pending.append(table.request_position_rate([Axis.INNER], log.t_s))
        clock.advance(700)  # and far beyond: the world is made there, up to its limit
        world.step(clock.room(world.sample_index))
        gate.set()
        for k, reading in zip((100, 200, 300), pending):
            ((angle, _),) = reading()
            assert angle == pytest.approx(_angle_deg(k / RATE_HZ), abs=1e-6)
        # each read logged at the IMU time it was asked at, in the order asked
        reads = [(t, sent) for t, sent, _ in log.entries if " read 0x6064" in sent]
        assert [t for t, _ in reads[-3:]] == [0.5, 1.0, 1.5]
    finally:
        table.close()
        server.close()


def test_a_wire_runs_recorded_table_readings_on_their_way_track_the_plan():
    cfg = settings.load_config()  # wire: kvh1750 and scpi-table on loopback TCP
    live, log = TableRows(), CommandLog()
    with SimHardware(cfg.settings, command_log=log) as hw:
        assert hw.table.readings_in_flight == PINNED_READINGS
        path = spin_check.build_path(cfg)
        runner = Runner(path, cfg.settings, hw.imu, hw.table, spin_check.make_chain(cfg),
                        command_log=log, host_clock=hw.host_clock, live=live)
        assert runner.run().status == "completed"
    moving = [r for r in live.rows if r[4] != 0.0]
    assert len(moving) >= 6  # two 90 deg turns, read every IMU second of each
    for t, axis, demand, actual, rate in live.rows:
        (ref,), (ref_rate,) = path.profile_deg(np.array([t]), Axis(axis))
        assert demand == pytest.approx(ref, abs=1e-12)
        # a move starts a lead after it is sent and a reading reads a lead ahead too:
        # the table's answer is the plan at the reading's IMU time
        assert actual == pytest.approx(ref, abs=TOL_DEG)
        assert rate == pytest.approx(ref_rate, abs=TOL_DEG)
    # every reading is in the table log, at the IMU time of its record
    logged = {t for t, sent, _ in log.entries if sent.startswith(":read:position?")}
    assert {t for t, *_ in live.rows} <= logged

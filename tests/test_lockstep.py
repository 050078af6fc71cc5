"""The lockstep hold (drivers/sim/lockstep.py): while the host promises no move, the
world is made ahead of the horizon, through a move under way as through a rest, yet every
command still acts at the horizon, a silence or a timed table drill is met as it comes,
a move behind the made samples is refused and a halt never rewrites them."""

from __future__ import annotations

import multiprocessing
import os
import signal
import time

import pytest

from bench import settings
from bench.hardware.simulated import SimHardware
from bench.runner import CommandLog, Runner
from drivers.errors import DeviceError, TableError
from drivers.sim.lockstep import HostClock
from drivers.sim.scenario import SimSettings
from drivers.sim.table_common import TableFaults
from drivers.sim.table_scpi import ScpiResponder
from drivers.sim.world import World
from drivers.table.base import Axis
from procedures import spin_check


def test_a_hold_lets_the_world_run_ahead_while_commands_act_at_the_horizon():
    clock = HostClock(200.0, lead_samples=10, max_ahead_samples=50)
    clock.begin()
    clock.advance(20)
    assert clock.horizon_slot() == clock.limit_slot() == 30
    clock.hold_until(40)  # no move before 40 samples: the world may be made to 40 + lead
    assert clock.horizon_slot() == 30 and clock.limit_slot() == 50
    assert clock.room(30) == 20 and clock.command_slot(45) == 30
    clock.hold_until(500)  # capped: at most max_ahead beyond the processed samples
    assert clock.limit_slot() == 20 + 50 + 10
    clock.hold_until(9000, at_rest=True)  # every axis at rest: the rest run-ahead (40 s)
    assert clock.limit_slot() == 20 + clock.rest_ahead_samples + 10 == 20 + 8000 + 10
    clock.hold_until(9000)  # a move under way again: max_ahead
    assert clock.limit_slot() == 20 + 50 + 10
    clock.hold_until(500)
    clock.advance(600)  # past the hold: the plain lead again
    assert clock.limit_slot() == clock.horizon_slot() == 610
    assert clock.end_samples() == 610
    # a host waiting on a silent device lets time pass from the limit, not the horizon
    clock.hold_until(620)
    clock.let_time_pass(5)
    assert clock.host_samples == 625 and clock.horizon_slot() == 635



def test_in_a_hold_the_emulator_steps_growing_blocks_up_to_a_quarter_of_the_run_ahead():
    """The claim waits for a quarter of the span the host's processing can free: the
    lead outside a hold, the run-ahead in one, what is left of it near its end; so the
    world is stepped in a few large blocks, never waiting for samples the host cannot
    free before it moves the table. A block is no larger than what the host has in
    hand (at least the lead): after a command, when the host has nearly caught up, the
    blocks start small and double, each made while the host processes the last."""
    clock = HostClock(200.0, lead_samples=8, max_ahead_samples=400)
    clock.begin()
    clock.advance(100)
    assert clock.claim(105) == 3  # the lead's quarter (2) is free: no wait
    clock.hold_until(1000)  # the world may be made to 100 + 400 + 8
    made, blocks = 100, []
    while made < 508:
        blocks.append(clock.claim(made))
        made += blocks[-1]
    assert blocks == [8, 8, 16, 32, 64, 128, 152]  # doubling, up to the room left
    t0 = time.monotonic()
    assert clock.claim(450) == 58  # fewer than a quarter of the 408 span: waited, timed out
    assert time.monotonic() - t0 >= 0.004
    clock.advance(300)  # now 258 free of a 458 span, and 150 in the host's hand
    assert clock.claim(450) == 150
    clock.hold_until(310)  # near the hold's end the span shrinks: 310 + 8 - 312 = 6
    assert clock.claim(312) == 6
    t0 = time.monotonic()
    clock.advance(310)
    assert clock.claim(318) == 0 and time.monotonic() - t0 >= 0.004  # nothing to free

def test_a_silence_drill_is_not_made_ahead_of_the_horizon():
    clock = HostClock(200.0, lead_samples=10)
    clock.set_silence((100, 300))  # slots the IMU will not send
    clock.begin()
    clock.advance(60)
    clock.hold_until(1000)
    assert clock.limit_slot() == 100  # up to the silence, not into it
    clock.advance(95)
    assert clock.limit_slot() == clock.horizon_slot() == 105  # into it: the plain lead
    clock.note_produced(105)
    assert clock.stalled_samples(0) == 105  # all sent is here: the host sees the stall
    clock.let_time_pass(1)
    assert clock.horizon_slot() == 106
    clock.note_produced(300)  # past the silence: holds run ahead again
    clock.advance(290)
    clock.hold_until(5000)
    assert clock.limit_slot() == 290 + clock.max_ahead_samples + 10


def test_the_world_refuses_a_move_behind_the_samples_it_made_and_a_stop_moves_nothing():
    world = World(SimSettings.from_config({}))
    clock = HostClock(world.rate_hz, lead_samples=10)
    world.attach_host_clock(clock)
    clock.begin()
    clock.hold_until(100)
    world.step(clock.room(0))  # made ahead through the hold
    assert world.sample_index == 110 and world.command_time_s == 10 / world.rate_hz
    ax = world.axes[Axis.INNER]
    times = [0.0, 0.02, 10 / world.rate_hz, world.time_s]
    before = [ax.state(t) for t in times]
    with pytest.raises(TableError, match="behind the samples already made"):
        world.move_by(1, 90.0)
    world.stop(1)  # an abort meets the axis at rest: the motion made is unchanged
    assert [ax.state(t) for t in times] == before
    clock.advance(100)  # the host reaches its hold: a move acts at the horizon again
    world.move_by(1, 90.0)
    assert world.axes[Axis.INNER].motion_end_s > world.time_s


def _moving_world(run_ahead: bool) -> tuple[World, HostClock]:
    """A world whose inner axis starts a 90 deg move at the horizon; stepped to the
    host's hold (run ahead) or only to the horizon."""
    world = World(SimSettings.from_config({}))
    clock = HostClock(world.rate_hz, lead_samples=10, max_ahead_samples=400)
    world.attach_host_clock(clock)
    clock.begin()
    world.step(clock.room(0))
    world.move_by(1, 90.0)  # acts at the horizon, slot 10
    clock.hold_until(400 if run_ahead else 0)
    world.step(clock.room(world.sample_index))
    return world, clock


def test_a_move_under_way_is_made_ahead_and_its_status_reads_at_the_horizon():
    ahead, clock = _moving_world(run_ahead=True)
    plain, _ = _moving_world(run_ahead=False)
    assert ahead.sample_index == 410 and plain.sample_index == 10
    assert ahead.axes[Axis.INNER].rate_deg_s(ahead.time_s) > 0.0  # made mid-move
    # the table's present is the horizon in both: the same status, its history kept
    for advanced in (0, 150, 300):
        clock.advance(advanced)
        now = ahead.command_time_s
        plain.step(int(round(now * plain.rate_hz)) - plain.sample_index)
        assert ahead.axis_status(1) == plain.axes[Axis.INNER].status(now)
        assert ahead.axis_status(1).state == "Moving"


def test_a_halt_in_a_move_made_ahead_acts_where_the_world_has_got_to():
    world, clock = _moving_world(run_ahead=True)
    ax = world.axes[Axis.INNER]
    times = [0.02, world.command_time_s, world.time_s - 1e-6]  # inside the made samples

    def angle_rate() -> list[tuple[float, float]]:
        return [ax.state(t)[:2] for t in times]

    made = angle_rate()
    world.stop(1)  # an abort's stop: the samples made still show the motion
    assert angle_rate() == made
    assert ax.motion_end_s > world.time_s and ax.rate_deg_s(ax.motion_end_s) == 0.0
    world.set_interlock(1, False)  # power off: halts at once, again at the world's present
    assert angle_rate() == made
    assert ax.rate_deg_s(world.time_s + 1e-6) == 0.0


def test_a_timed_table_drill_keeps_the_world_at_the_horizon_until_it_fires():
    world = World(SimSettings.from_config({}))
    clock = HostClock(world.rate_hz, lead_samples=10, max_ahead_samples=1000)
    world.attach_host_clock(clock)
    table = ScpiResponder(world, TableFaults(interlock_trip_at_s=1.0))  # slot 200
    clock.begin()
    clock.hold_until(800)
    assert clock.limit_slot() == 200  # not made past the drill ahead of the horizon
    clock.advance(195)
    assert clock.limit_slot() == clock.horizon_slot() == 205  # due, not fired yet
    world.step(clock.room(0))
    assert table.handle("*idn?") is not None  # the drill fires at this horizon
    assert world.axes[Axis.INNER].interlock == "Open"
    assert clock.limit_slot() == 800 + 10  # none left: the hold runs ahead again


def test_a_wire_run_holds_through_its_dwells_and_moves_and_steps_at_the_planned_samples():
    cfg = settings.load_config()  # wire: kvh1750 and scpi-table on loopback TCP
    log = CommandLog()
    with SimHardware(cfg.settings, command_log=log) as hw:
        clock = hw.host_clock
        holds: list[int] = []
        rests: list[tuple[bool, bool]] = []  # (held at rest, every move verified)
        ahead: list[int] = []
        moving: list[int] = []  # the same, while a move is under way
        hold, advance = clock.hold_until, clock.advance

        def spy_hold(n: int, at_rest: bool = False) -> None:
            holds.append(n)
            rests.append((at_rest, not runner._pending))
            hold(n, at_rest)

        def spy_advance(n: int) -> None:
            # made beyond the horizon: what the host got (n) or what the emulator (a
            # process of its own) noted it produced
            ahead.append(max(n, clock.progress_mark()[0]) - clock.horizon_slot())
            if runner._pending:  # what the clock lets the world make: a busy host may
                # not have made any of it yet when the host advances
                moving.append(clock.limit_slot() - clock.horizon_slot())
            advance(n)

        clock.hold_until, clock.advance = spy_hold, spy_advance
        path = spin_check.build_path(cfg)
        runner = Runner(path, cfg.settings, hw.imu, hw.table, spin_check.make_chain(cfg),
                        command_log=log, host_clock=clock)
        outcome = runner.run()
        lead = clock.lead_samples
        frames = hw.imu.health.frames
    assert outcome.status == "completed"
    # held until one sample before each step's (1 s, 6 s) and the path's end (11 s)
    assert sorted(set(holds)) == [199, 1199, 2199]
    # at rest exactly while every move is verified in position, and both kinds seen
    assert all(at_rest == verified for at_rest, verified in rests)
    assert {at_rest for at_rest, _ in rests} == {True, False}
    assert max(ahead) > 0  # the world was made beyond the horizon in the dwells
    assert moving and max(moving) > 0  # and may be in the moves
    sent = [(t, s) for t, s, _ in log.entries if s.startswith(":demand")]
    assert sent == [(1.0, ":demand:delta 1,90.000000"), (6.0, ":demand:delta 2,90.000000")]
    assert frames == 2200 + lead  # the recording still ends at the horizon


def test_a_run_the_table_fails_still_records_up_to_the_horizon(monkeypatch):
    """The table stops answering at 5 s: the run fails there, at the same IMU time every
    run, and its recording still ends where the world was allowed to run, not wherever
    the last read stopped (reads of 10 samples make that well short of it)."""
    from drivers.imu import can_imu_driver

    monkeypatch.setattr(can_imu_driver, "MAX_FRAMES_PER_READ", 30)
    cfg = settings.load_config(sets=["imu.protocol=can-imu", "table.protocol=cia402",
                                     "sim.faults.table_no_reply_at_s=5"])
    log = CommandLog()
    with SimHardware(cfg.settings, command_log=log) as hw:
        runner = Runner(spin_check.build_path(cfg), cfg.settings, hw.imu, hw.table,
                        spin_check.make_chain(cfg), command_log=log,
                        host_clock=hw.host_clock)
        outcome = runner.run()
        end = hw.host_clock.end_samples()
        received, frames = runner._received, hw.imu.health.frames
    assert outcome.status == "failed" and "did not answer" in (outcome.reason or "")
    assert outcome.t_imu_s == 5.0
    assert received == frames == end > 1000 + 10


def test_a_device_process_killed_holding_the_clock_lock_leaves_no_wait_behind():
    # the host finds the peer gone while it waits for the lock; once the peer has ended,
    # reading the clock (the run's truth keys, after the device process died) returns
    ctx = multiprocessing.get_context("fork")
    clock = HostClock(200.0, context=ctx)

    def hold_and_die() -> None:
        clock._lock.acquire()
        os.kill(os.getpid(), signal.SIGKILL)

    child = ctx.Process(target=hold_and_die)
    child.start()
    child.join(10)
    assert child.exitcode == -signal.SIGKILL
    clock.watch_peer(lambda: None if child.is_alive() else "peer gone")
    t0 = time.monotonic()
    with pytest.raises(DeviceError, match="peer gone"):
        clock.stream_start_slot()
    clock.peer_ended()
    assert clock.stream_start_slot() == 0
    assert time.monotonic() - t0 < 5.0

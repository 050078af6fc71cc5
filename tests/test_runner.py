"""The runner on the direct simulated backend: timing by IMU time, in-position checks,
and the safety rules (every commanded axis stopped on every way out)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _table_checks import TableRows

from bench import settings
from bench.contracts import ChainHooks
from bench.errors import EXIT_ABORTED, EXIT_FAULT, PathLimitError
from bench.hardware.simulated import SimHardware
from bench.nav.attitude import DEG, dcm_to_rotvec, gimbal_dcm
from bench.nav.earth import EARTH_RATE_RAD_S
from bench.path import Path, Step
from bench.runner import CommandLog, Runner
from drivers.errors import TableError
from drivers.table.base import Axis
from procedures import spin_check


def direct_cfg(*sets: str) -> settings.Config:
    return settings.load_config(sets=["sim.transport=direct", "sim.batch_samples=10", *sets])


def run(cfg: settings.Config, path: Path | None = None, chain=None):
    log = CommandLog()
    with SimHardware(cfg.settings, command_log=log) as hw:
        path = path or spin_check.build_path(cfg)
        chain = chain or spin_check.make_chain(cfg)
        runner = Runner(path, cfg.settings, hw.imu, hw.table, chain, command_log=log)
        outcome = runner.run()
        after = {a: hw.world.axis_status(a) for a in (Axis.INNER, Axis.OUTER)}
        world_t = hw.world.time_s
    return outcome, log.entries, after, world_t


def moves(entries):
    return [(t, s) for t, s, _ in entries if s.startswith(("move_by", "move_to"))]


def test_spin_check_completes_and_gyros_see_the_gimbal_rotation():
    cfg = direct_cfg()
    outcome, entries, after, _ = run(cfg)
    assert outcome.status == "completed" and outcome.exit_code == 0
    # 11 s at 200 Hz, only the samples inside the path fed to the chain
    assert outcome.samples == 2200
    res = outcome.processing["spin_check"]
    rot = np.array([res["rotation_vector_deg"][k] for k in "xyz"])
    # independent reference: C_r^b at the end (conventions.md), inner then outer 90 deg
    expected = dcm_to_rotvec(gimbal_dcm(90 * DEG, 90 * DEG)) / DEG
    assert np.linalg.norm(expected) == pytest.approx(120.0)  # two orthogonal quarter turns
    # the gyros also sense Earth rate (plus the paper's gyro errors): < 11 s x 15 deg/h
    # plus ~100 ppm of 180 deg of turning
    earth_deg = EARTH_RATE_RAD_S / DEG * 11.0
    assert np.max(np.abs(rot - expected)) < earth_deg + 0.05
    # moves issued at the first batch end at or after their at_s (1 s and 6 s)
    m = moves(entries)
    assert [s for _, s in m] == ["move_by 1 90", "move_by 2 90"]
    assert 1.0 <= m[0][0] < 1.0 + 0.05 + 1e-9 and 6.0 <= m[1][0] < 6.05 + 1e-9
    # both axes stopped at the end, and at rest in position
    stops = [s for _, s, _ in entries if s.startswith("stop")]
    assert stops == ["stop 1", "stop 2"]
    for axis in (Axis.INNER, Axis.OUTER):
        assert after[axis].position_deg == pytest.approx(90.0, abs=1e-9)
        assert after[axis].rate_deg_s == 0.0


def test_a_move_at_the_limits_already_set_sends_none_and_still_runs_at_them():
    # three turns of the inner axis: the second at the first's limits, the third slower
    steps = [Step(0.5, Axis.INNER, "move_by", 90.0, 30, 30),
             Step(5.0, Axis.INNER, "move_by", 90.0, 30, 30),
             Step(9.5, Axis.INNER, "move_by", 90.0, 15, 30)]
    outcome, entries, after, _ = run(direct_cfg(), Path("limits", 17.0, steps),
                                     _CountingChain())
    assert outcome.status == "completed"
    sent = [(t, s) for t, s, _ in entries if s.startswith(("set_limits", "move_by"))]
    assert [s for _, s in sent] == ["set_limits 1 30 30", "move_by 1 90", "move_by 1 90",
                                    "set_limits 1 15 30", "move_by 1 90"]
    # each turn lasted what its limits give (a 90 deg trapezoid: 4 s at 30, 30; 7 s at
    # 15, 30), checked in position, and the axis ended at 270 deg
    assert after[Axis.INNER].position_deg == pytest.approx(270.0, abs=1e-9)


def test_recorded_table_demand_is_the_path_profile_and_tracks_the_table():
    cfg = direct_cfg()
    live = TableRows()
    with SimHardware(cfg.settings) as hw:
        path = spin_check.build_path(cfg)
        runner = Runner(path, cfg.settings, hw.imu, hw.table, spin_check.make_chain(cfg),
                        live=live)
        assert runner.run().status == "completed"
    assert live.rows
    for t, axis, demand, actual, rate in live.rows:
        (ref,), (ref_rate,) = path.profile_deg(np.array([t]), Axis(axis))
        assert demand == pytest.approx(ref, abs=1e-12)
        # the direct table acts at once: its reading is the plan within the trapezoid's
        # rounding, in angle and rate
        assert actual == pytest.approx(ref, abs=1e-6) and rate == pytest.approx(ref_rate, abs=1e-6)
    # while an axis moves it is read every IMU second (each 90 deg turn lasts > 3 s)
    moving = [r for r in live.rows if r[4] != 0.0]
    assert len(moving) >= 4


class _CountingChain(ChainHooks):
    """A chain that only counts the pieces it is fed."""

    def __init__(self) -> None:
        self.feeds = 0

    def feed(self, batch) -> None:
        self.feeds += 1

    def live(self) -> dict:
        return {}

    def result(self) -> dict:
        return {}


def test_recorded_table_readings_are_the_same_whatever_the_read_sizes():
    # a move of each axis and long rests: 10-sample reads (20 a second) and 1000-sample
    # reads (5 s each) read the table at the same IMU times, with the same answers. The
    # second move starts past the first block of demands the recording evaluates.
    steps = [Step(1.0, Axis.INNER, "move_by", 90.0, 30, 30),
             Step(258.0, Axis.OUTER, "move_by", -90.0, 30, 30)]
    path = Path("rests", 400.0, steps)
    rows, feeds = {}, {}
    for n in (10, 1000):
        cfg = settings.load_config(sets=["sim.transport=direct", f"sim.batch_samples={n}"])
        live, chain = TableRows(), _CountingChain()
        with SimHardware(cfg.settings) as hw:
            runner = Runner(path, cfg.settings, hw.imu, hw.table, chain, live=live)
            assert runner.run().status == "completed"
        rows[n], feeds[n] = live.rows, chain.feeds
    assert rows[10] == rows[1000]
    for axis, moving_s in ((1, (1.0, 5.0)), (2, (258.0, 262.0))):
        times = [t for t, a, *_ in rows[10] if a == axis]
        grid = [t for t in times if abs(t - round(t)) < 1e-9]
        # every IMU second of its move, then every 60 s at rest
        assert [t for t in grid if moving_s[0] < t < moving_s[1]] == \
            [float(k) for k in range(int(moving_s[0]) + 1, int(moving_s[1]))]
        rest = [t for t in grid if t > moving_s[1] + 1]
        assert len(rest) >= 2 and set(np.diff(rest)) == {60.0}
    # the rests are not cut into IMU seconds: 5 s reads reach the chain mostly whole
    assert feeds[1000] < 400 / 5 * 2 < feeds[10]


def test_in_position_is_verified_before_the_next_move_on_an_axis():
    cfg = direct_cfg()
    # second move at 4.5 s, while the first (4 s long from 1 s) needs until 5 s:
    # Path.check refuses overlapping steps, so the runner never sees one...
    steps = [Step(1.0, Axis.INNER, "move_by", 90.0, 30, 30),
             Step(4.5, Axis.INNER, "move_by", 90.0, 30, 30)]
    with pytest.raises(PathLimitError, match="before the previous move"):
        run(cfg, Path("overlap", 10.0, steps))
    # ...and a table too slow for the plan (the world limited to 10 deg/s^2 under the
    # path's 30) is caught by the in-position check, never by a second move into it
    steps = [Step(0.5, Axis.INNER, "move_by", 90.0, 30, 30)]
    cfg2 = direct_cfg("table.settle_timeout_s=0.5")

    class SlowChain(spin_check.Chain):
        pass

    log = CommandLog()
    with SimHardware(cfg2.settings, command_log=log) as hw:
        hw.world.set_limits(Axis.INNER, 30.0, 30.0)
        table = hw.table

        class Limited:
            """The table driver, but the drive is weaker than the path assumes."""

            def __getattr__(self, name):
                return getattr(table, name)

            def set_limits(self, axis, rate, acc):
                table.set_limits(axis, rate, acc / 3.0)

        runner = Runner(Path("slow", 8.0, steps), cfg2.settings, hw.imu, Limited(),
                        SlowChain(cfg2), command_log=log)
        outcome = runner.run()
    assert outcome.exit_code == EXIT_FAULT
    assert "not in position" in outcome.reason and "axis 1" in outcome.reason
    assert [s for _, s, _ in log.entries if s.startswith("stop")] == ["stop 1"]


class FailingChain(spin_check.Chain):
    """A processing chain that raises at a given IMU time (a filter divergence, say)."""

    def __init__(self, cfg, at_s, exc):
        super().__init__(cfg)
        self.at_s, self.exc = at_s, exc

    def feed(self, batch):
        super().feed(batch)
        if batch.time_s[-1] >= self.at_s:
            raise self.exc


@pytest.mark.parametrize("exc, status, code", [
    (KeyboardInterrupt(), "aborted", EXIT_ABORTED),
    (TableError("table axis 2 answered ERR 5 fault latched", 5), "failed", EXIT_FAULT),
    (RuntimeError("a bug"), "failed", 1),
])
def test_every_way_out_stops_both_axes_mid_move(exc, status, code):
    cfg = direct_cfg()
    # at 7 s the outer axis is mid-turn (6 s to 10 s), the inner one at rest
    outcome, entries, after, world_t = run(cfg, chain=FailingChain(cfg, 7.0, exc))
    assert outcome.status == status and outcome.exit_code == code
    stops = [(t, s) for t, s, _ in entries if s.startswith("stop")]
    assert [s for _, s in stops] == ["stop 1", "stop 2"]
    assert all(abs(t - 7.0) <= 0.05 for t, _ in stops)
    # the world decelerates the outer axis at 30 deg/s^2 from 30 deg/s: it takes 1 s,
    # so right after the stop it is still turning, and it never reaches 90 deg
    assert after[Axis.OUTER].state in ("Moving", "Stopped")
    assert after[Axis.OUTER].position_deg < 90.0 - 1.0
    assert outcome.processing["spin_check"]["samples"] == pytest.approx(7.0 * 200, abs=10)


def test_lost_imu_stream_is_a_fault_naming_imu_time():
    cfg = direct_cfg()
    log = CommandLog()
    with SimHardware(cfg.settings, command_log=log) as hw:
        hw.imu.max_samples = 700  # the stream ends at 3.5 s
        runner = Runner(spin_check.build_path(cfg), cfg.settings, hw.imu, hw.table,
                        spin_check.make_chain(cfg), command_log=log, imu_label="IMU test")
        outcome = runner.run()
    assert outcome.exit_code == EXIT_FAULT
    assert "IMU test" in outcome.reason and "3.500 s" in outcome.reason
    assert [s for _, s, _ in log.entries if s.startswith("stop")] == ["stop 1", "stop 2"]


def test_path_beyond_travel_sends_no_motion_command():
    cfg = direct_cfg("table.outer_travel_deg=[-45, 45]")
    outcome_err = None
    log = CommandLog()
    with SimHardware(cfg.settings, command_log=log) as hw:
        runner = Runner(spin_check.build_path(cfg), cfg.settings, hw.imu, hw.table,
                        spin_check.make_chain(cfg), command_log=log)
        with pytest.raises(PathLimitError, match=r"target 90 deg is beyond the travel"):
            runner.run()
    assert log.entries == [] and outcome_err is None
    assert math.isclose(hw.world.time_s, 0.0)


# -- the lockstep host clock (simulated wire runs) ------------------------------------
def test_host_clock_horizon_is_the_processed_samples_plus_the_lead():
    from drivers.sim.lockstep import HostClock, default_lead_samples

    assert default_lead_samples(200.0) == 100 and default_lead_samples(50.0) == 32
    clock = HostClock(200.0, lead_samples=8)
    assert clock.horizon_slot() == 0 and clock.room(0) == 0  # nothing before begin()
    assert clock.wait_for_room(0, 1, timeout_s=0.01) == 0    # times out, no room
    clock.set_stream_start(3)
    clock.begin()
    assert clock.horizon_slot() == 3 + 8 and clock.end_samples() == 8
    clock.advance(5)
    clock.advance(2)  # monotonic: an older count is ignored
    assert clock.host_samples == 5 and clock.horizon_slot() == 16
    assert clock.horizon_time_s() == 16 / 200.0
    assert clock.room(10) == 6 and clock.room(20) == 0
    assert clock.claim(10) == 6  # a quarter of the lead (2) is free: no wait


def test_host_clock_wakes_a_waiting_emulator_once_its_room_is_there():
    import threading
    import time

    from drivers.sim.lockstep import HostClock

    clock = HostClock(200.0, lead_samples=40)
    clock.begin()
    got = []
    t = threading.Thread(target=lambda: got.append(clock.wait_for_room(40, 10, 5.0)))
    t.start()
    time.sleep(0.05)
    clock.advance(4)   # room 4 < 10: the waiter sleeps on
    time.sleep(0.05)
    assert t.is_alive()
    clock.advance(12)  # room 12: woken
    t.join(2.0)
    assert not t.is_alive() and got == [12]


def test_wire_run_commands_at_the_planned_sample_and_the_table_acts_one_lead_later():
    cfg = settings.load_config()  # wire: kvh1750 and scpi-table on loopback TCP
    log = CommandLog()
    with SimHardware(cfg.settings, command_log=log) as hw:
        lead = hw.host_clock.lead_samples
        runner = Runner(spin_check.build_path(cfg), cfg.settings, hw.imu, hw.table,
                        spin_check.make_chain(cfg), command_log=log,
                        host_clock=hw.host_clock)
        outcome = runner.run()
        assert outcome.status == "completed"
        # the moves go out exactly at 1 s and 6 s of IMU time, whatever the batches
        sent = [(t, s) for t, s, _ in log.entries if s.startswith(":demand")]
        assert sent == [(1.0, ":demand:delta 1,90.000000"), (6.0, ":demand:delta 2,90.000000")]
        # the world took the inner move at its horizon, 1 s + lead: at rest up to that
        # slot end, then 30 deg/s^2 from rest (a = 30: 0.5 a t^2 one slot later)
        k = 200 + lead  # IMU samples to the end of the slot at 1 s + lead
        assert hw.truth_at_imu_time(k / 200.0)["inner_deg"] == 0.0
        assert hw.truth_at_imu_time((k + 1) / 200.0)["inner_deg"] == \
            pytest.approx(0.5 * 30.0 * 0.005 ** 2, rel=1e-9)
        # and the recording stops at the horizon: the path's 11 s plus the lead
        assert hw.imu.health.frames == 2200 + lead

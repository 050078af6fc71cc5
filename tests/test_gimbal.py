"""SimAxis against the trapezoid formulas and hand-computed profiles; the direct backend."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bench.nav.trapezoid import move_duration_s, move_profile
from drivers.errors import InterlockOpen, LimitExceeded, TableError
from drivers.imu.base import Imu
from drivers.sim.direct import DirectImu, DirectTable
from drivers.sim.gimbal import SimAxis
from drivers.sim.scenario import SimSettings
from drivers.sim.world import World
from drivers.table.base import Axis, AxisLimits, Turntable


def axis(travel=None) -> SimAxis:
    return SimAxis(1, AxisLimits(30.0, 30.0, travel))


@pytest.mark.parametrize("distance", [90.0, -90.0, 10.0, 720.0, 0.25])
def test_rest_to_rest_matches_trapezoid(distance):
    a = axis()
    a.move_by(2.0, distance)
    total = move_duration_s(distance, 30.0, 30.0)
    assert a.motion_end_s == pytest.approx(2.0 + total, abs=1e-12)
    t = np.linspace(0.0, total + 0.5, 101)
    angle, rate = move_profile(t, distance, 30.0, 30.0)
    got = np.array([a.state(2.0 + x)[:2] for x in t])
    np.testing.assert_allclose(got[:, 0], angle, atol=1e-9)
    np.testing.assert_allclose(got[:, 1], rate, atol=1e-9)
    assert a.status(2.0 + total / 2).state == "Moving"
    assert a.status(2.0 + total).state == "InPosition"
    assert a.status(2.0 + total).position_deg == distance


def test_hand_computed_times():
    assert axis().move_to(0.0, 90.0) == pytest.approx(4.0)  # 1 s ramp, 2 s cruise, 1 s ramp
    assert axis().move_to(0.0, 10.0) == pytest.approx(2 * math.sqrt(10 / 30))  # triangle
    a = axis()
    a.move_to(0.0, 90.0)
    assert list(a.breakpoints(0.0, 10.0)) == pytest.approx([1.0, 3.0, 4.0])
    assert [a.state(t)[2] for t in (0.5, 2.0, 3.5, 5.0)] == [30.0, 0.0, -30.0, 0.0]


def _moving_axis() -> SimAxis:
    """At t = 1.5 s into a 90 deg move: at 30 deg, moving at 30 deg/s."""
    a = axis()
    a.move_to(0.0, 90.0)
    assert a.state(1.5)[:2] == pytest.approx((30.0, 30.0))
    return a


def test_new_target_while_moving_continues_smoothly():
    a = _moving_axis()
    # 20 deg to go, 15 deg needed to stop: cruise 5 deg (1/6 s), then a 1 s ramp down
    assert a.move_to(1.5, 50.0) == pytest.approx(1.5 + 1 / 6 + 1.0)
    assert a.state(1.5)[1] == pytest.approx(30.0)  # rate continuous at the command
    assert a.state(10.0)[:2] == (50.0, 0.0)


def test_target_too_close_while_moving_stops_then_returns():
    a = _moving_axis()
    end = a.move_to(1.5, 35.0)  # stops at 45 deg after 1 s, then comes back 10 deg
    assert end == pytest.approx(2.5 + 2 * math.sqrt(10 / 30))
    assert a.state(2.5)[:2] == pytest.approx((45.0, 0.0))
    peak = max(a.angle_deg(t) for t in np.linspace(1.5, end, 2001))
    assert peak == pytest.approx(45.0, abs=1e-6)
    assert a.state(end + 1)[:2] == (35.0, 0.0)


def test_reverse_while_moving():
    a = _moving_axis()
    assert a.move_to(1.5, 0.0) == pytest.approx(1.5 + 1.0 + 45 / 30 + 1.0)


def test_stop_decelerates_at_the_acc_limit_then_holds():
    a = _moving_axis()
    assert a.stop(1.5) == pytest.approx(2.5)
    assert a.state(2.0)[:3] == pytest.approx((30 + 15 - 3.75, 15.0, -30.0))
    assert a.status(2.0).state == "Moving"
    st = a.status(3.0)
    assert (st.state, st.position_deg, st.rate_deg_s) == ("Stopped", 45.0, 0.0)
    assert a.move_by(3.0, 10.0) > 3.0  # from the held angle
    assert a.state(10.0)[0] == 55.0


def test_estop_is_immediate_and_opens_the_interlock():
    a = _moving_axis()
    a.estop(1.5)
    st = a.status(1.5 + 1e-9)
    assert (st.rate_deg_s, st.interlock, st.state) == (0.0, "Open", "Stopped")
    assert st.position_deg == pytest.approx(30.0)
    with pytest.raises(InterlockOpen, match="interlock open"):
        a.move_by(2.0, 1.0)
    a.enable(2.0)
    a.move_by(2.0, 1.0)


def test_rate_mode_ramps_at_the_acc_limit():
    a = axis()
    with pytest.raises(InterlockOpen, match="mode Position, expected Rate"):
        a.set_rate(0.0, 10.0)
    a.set_mode(0.0, "Rate")
    assert a.set_rate(0.0, 20.0) == pytest.approx(2 / 3)
    assert a.status(1.0).state == "Moving"
    assert a.set_rate(5.0, -20.0) == pytest.approx(5.0 + 4 / 3)
    angle_5 = 0.5 * 30 * (2 / 3) ** 2 + 20 * (5 - 2 / 3)
    assert a.angle_deg(5.0) == pytest.approx(angle_5)
    assert a.angle_deg(5.0 + 2 / 3) == pytest.approx(angle_5 + 20 * (2 / 3) / 2)  # at rest
    a.set_rate(10.0, 0.0)
    assert a.status(20.0).state == "Stopped"


def test_limits_refuse_never_clip():
    a = axis(travel=(-10.0, 100.0))
    with pytest.raises(LimitExceeded, match=r"travel \[-10, 100\]"):
        a.move_to(0.0, 120.0)
    assert a.state(5.0)[0] == 0.0  # nothing moved
    with pytest.raises(LimitExceeded, match="outside"):
        a.set_limits(31.0, 10.0)
    with pytest.raises(LimitExceeded):
        a.set_limits(10.0, 0.0)
    a.set_limits(10.0, 5.0)
    assert a.move_to(0.0, 20.0) == pytest.approx(move_duration_s(20.0, 10.0, 5.0))
    b = axis()
    b.set_mode(0.0, "Rate")
    with pytest.raises(LimitExceeded, match=r"beyond the limit \+-30"):
        b.set_rate(0.0, -31.0)


def test_faults_latch_until_cleared():
    a = _moving_axis()
    a.inject_fault(1.5, 7)
    st = a.status(2.0)
    assert (st.state, st.fault_code, st.interlock, st.rate_deg_s) == ("Fault", 7, "Fault", 0.0)
    with pytest.raises(TableError) as e:
        a.move_by(2.0, 1.0)
    assert e.value.code == 5
    with pytest.raises(TableError):
        a.enable(2.0)
    a.clear_fault()
    with pytest.raises(InterlockOpen):
        a.move_by(2.0, 1.0)
    a.enable(2.0)
    assert a.status(2.0).state == "Stopped"


def test_world_gimbal_truth_follows_the_profile():
    w = World(SimSettings.from_config({}))
    w.step(100)  # the move starts at t = 0.5 s, the world's current time
    w.move_by(Axis.OUTER, -180.0)
    s = w.step(1400)
    angle, _ = move_profile(s.time_s - 0.5, -180.0, 30.0, 30.0)
    np.testing.assert_allclose(s.outer_deg, angle, atol=1e-9)
    assert w.axis_status(Axis.OUTER).state == "InPosition"


def test_direct_backend_implements_the_interfaces():
    w = World(SimSettings.from_config({"sim": {"scenario": "realistic"}}))
    imu = DirectImu(w, batch_samples=50)
    table = DirectTable(w, {Axis.INNER: AxisLimits(20.0, 10.0)})
    assert isinstance(imu, Imu) and isinstance(table, Turntable)
    assert table.limits(Axis.INNER).max_rate_deg_s == 20.0
    with imu:
        assert imu.configure() == 200.0
        with pytest.raises(ValueError, match="200 Hz"):
            imu.configure(500)
        table.move_by(Axis.INNER, 90.0)
        batches = []
        while table.status(Axis.INNER).state != "InPosition":
            batches.append(imu.read())
        table.set_rate(Axis.OUTER, 5.0)
        batches.append(imu.read())
    total = move_duration_s(90.0, 20.0, 10.0)
    assert len(batches) == math.ceil(total * 200 / 50) + 1
    assert batches[1].time_s[0] == pytest.approx(51 / 200)
    assert np.all(batches[0].status == 0x77)
    assert imu.health.frames == 50 * len(batches)
    assert table.status(Axis.OUTER).mode == "Rate"
    table.estop()
    assert table.status(Axis.OUTER).interlock == "Open"
    assert table.status(Axis.OUTER).rate_deg_s == 0.0
    limited = DirectImu(World(SimSettings.from_config({})), 100, max_samples=150)
    assert [len(b) for b in limited.batches()] == [100, 50]


def test_lower_limits_while_moving_slow_down_first():
    a = _moving_axis()  # 30 deg/s at t = 1.5
    a.set_limits(10.0, 30.0)
    end = a.move_to(1.5, 200.0)
    # 30 -> 10 deg/s in 2/3 s covering 80/6 deg, cruise, then 1/3 s down covering 5/3 deg
    cruise = 200.0 - 30.0 - 80 / 6 - 5 / 3
    assert end == pytest.approx(1.5 + 2 / 3 + cruise / 10 + 1 / 3)
    assert a.state(1.5 + 2 / 3 + 0.1)[1] == pytest.approx(10.0)
    assert a.state(end)[:2] == (200.0, 0.0)


@pytest.mark.slow
def test_world_is_safe_to_query_from_another_thread():
    import threading

    def run(poll: bool):
        w = World(SimSettings.from_config({"sim": {"scenario": "realistic"}}))
        w.move_by(1, 360.0)
        stop = threading.Event()
        seen = []

        def poller():
            while not stop.is_set():
                seen.append(w.axis_status(1).position_deg)
                w.truth_now()

        th = threading.Thread(target=poller)
        if poll:
            th.start()
        parts = [w.step(37) for _ in range(100)]
        stop.set()
        if poll:
            th.join()
            assert len(seen) > 0
        return np.concatenate([p.dtheta_rad for p in parts])

    assert np.array_equal(run(True), run(False))

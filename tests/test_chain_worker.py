"""The chain fed on a thread of its own (bench/chain_worker.py): the same figures as fed
in line, errors raised in the runner's thread once, a live state that never waits, a
bounded backlog, and the runner's safety rules kept with it."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from _short_selfcal import SHORT_SELFCAL_SETS
from test_runner import FailingChain, direct_cfg

from bench import settings
from bench.chain_worker import ChainWorker
from bench.errors import EXIT_ABORTED, EXIT_FAULT
from bench.hardware.simulated import SimHardware
from bench.nav.errors import FilterDiverged
from bench.runner import CommandLog, Runner
from drivers.errors import TableError
from procedures import self_calibration, spin_check


def _batches(cfg: settings.Config, seconds: float) -> list:
    """The spin-check's IMU data through the direct backend, in reads of 10 samples
    (the table moves as the path says)."""
    out = []
    log = CommandLog()
    with SimHardware(cfg.settings, command_log=log) as hw:
        runner = Runner(spin_check.build_path(cfg), cfg.settings, hw.imu, hw.table,
                        _Keep(cfg, out), command_log=log, chain_thread=False)
        runner.run()
    return [b for b in out if b.time_s[-1] <= seconds + 1e-9]


class _Keep(spin_check.Chain):
    """A spin-check chain that also keeps the batches it is fed."""

    def __init__(self, cfg, out):
        super().__init__(cfg)
        self.out = out

    def feed(self, batch):
        self.out.append(batch)
        super().feed(batch)


class _Held(spin_check.Chain):
    """A spin-check chain that takes each batch only once ``gate`` is set."""

    def __init__(self, cfg, gate: threading.Event):
        super().__init__(cfg)
        self.gate = gate

    def feed(self, batch):
        self.gate.wait(5.0)
        super().feed(batch)


def test_a_chain_fed_on_its_thread_gives_the_figures_of_one_fed_in_line():
    cfg = direct_cfg()
    batches = _batches(cfg, 11.0)
    inline, threaded = spin_check.make_chain(cfg), spin_check.make_chain(cfg)
    worker = ChainWorker(threaded, 200.0)
    for b in batches:
        inline.feed(b)
        worker.feed(b)
    worker.close()
    assert worker.result() == inline.result()
    assert worker.result()["spin_check"]["samples"] == 2200
    worker.live()  # asked of a closed worker: answered, and nothing waits on it
    assert worker.result() == inline.result()


def test_the_self_calibrations_filter_fed_on_its_thread_is_the_same_bit_for_bit():
    """The calibration chain (its compiled filter, the reverse and forward passes, the
    fine alignment) over a short direct self-calibration, fed in line by the runner and
    then, with the same batches, on a thread: estimates and history identical."""
    cfg = settings.load_config(sets=["sim.transport=direct", "sim.batch_samples=50",
                                     *SHORT_SELFCAL_SETS])
    out: list = []

    class Keep(self_calibration.Chain):
        def feed(self, batch):
            out.append(batch)
            super().feed(batch)

    log = CommandLog()
    with SimHardware(cfg.settings, command_log=log) as hw:
        inline = Keep(cfg)
        runner = Runner(self_calibration.build_path(cfg), cfg.settings, hw.imu, hw.table,
                        inline, command_log=log, chain_thread=False)
        assert runner.run().status == "completed"
    worker = ChainWorker(self_calibration.make_chain(cfg), 200.0)
    for b in out:
        worker.feed(b)
    worker.close()
    assert worker.result() == inline.result() and inline.result()["calibration"]
    assert _same(inline.history(), worker.history())


def _same(a, b) -> bool:
    """Equal, bit for bit, through dicts, lists and arrays."""
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(
            _same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple, np.ndarray)):
        return np.array_equal(np.asarray(a), np.asarray(b))
    return bool(a == b)


def test_an_error_of_the_chain_is_raised_once_by_the_next_call_and_the_rest_is_dropped():
    cfg = direct_cfg()
    batches = _batches(cfg, 11.0)
    chain = FailingChain(cfg, 3.0, FilterDiverged("the test filter diverged"))
    worker = ChainWorker(chain, 200.0)
    raised = 0
    for b in batches:
        try:
            worker.feed(b)
        except FilterDiverged:
            raised += 1
        time.sleep(0.0005)
    try:
        worker.drain()
    except FilterDiverged:
        raised += 1
    worker.close()
    assert raised == 1
    # the figures of what the chain took before it failed, as the runner keeps them
    assert worker.result()["spin_check"]["samples"] == pytest.approx(3.0 * 200, abs=10)


def test_live_answers_at_once_with_the_state_after_the_batches_before_the_last_call():
    cfg = direct_cfg()
    batches = _batches(cfg, 11.0)
    gate = threading.Event()
    worker = ChainWorker(_Held(cfg, gate), 200.0)
    assert worker.live() == {}  # nothing taken yet
    for b in batches[:100]:  # 1000 samples: 5 s
        worker.feed(b)
    t0 = time.perf_counter()
    state = worker.live()  # asks for the state after these 100 batches
    assert time.perf_counter() - t0 < 0.5 and state == {}
    gate.set()
    worker.drain()
    time.sleep(0.05)
    assert worker.live()["time_s"] == pytest.approx(1000 / 200.0)
    worker.close()


def test_feed_waits_once_the_backlog_passes_its_bound(caplog):
    cfg = direct_cfg()
    batches = _batches(cfg, 2.0)
    gate = threading.Event()
    worker = ChainWorker(_Held(cfg, gate), 200.0, max_backlog_s=0.5)  # 100 samples
    done = threading.Event()

    def feed_all():
        for b in batches[:30]:  # 300 samples
            worker.feed(b)
        done.set()

    with caplog.at_level("WARNING", logger="bench.chain_worker"):
        threading.Thread(target=feed_all, daemon=True).start()
        assert not done.wait(0.3)  # held at the bound
        gate.set()
        assert done.wait(5.0)
    worker.close()
    assert worker.result()["spin_check"]["samples"] == 300
    said = [r.getMessage() for r in caplog.records if r.name == "bench.chain_worker"]
    assert len(said) == 1 and "behind the stream" in said[0], said  # said once


@pytest.mark.parametrize("exc, status, code", [
    (KeyboardInterrupt(), "aborted", EXIT_ABORTED),
    (TableError("table axis 2 answered ERR 5 fault latched", 5), "failed", EXIT_FAULT),
    (RuntimeError("a bug"), "failed", 1),
])
def test_a_runner_with_its_chain_on_a_thread_stops_both_axes_on_every_way_out(exc, status,
                                                                              code):
    cfg = direct_cfg()
    log = CommandLog()
    before = {t for t in threading.enumerate() if t.name == "bench-chain"}
    with SimHardware(cfg.settings, command_log=log) as hw:
        runner = Runner(spin_check.build_path(cfg), cfg.settings, hw.imu, hw.table,
                        FailingChain(cfg, 7.0, exc), command_log=log, chain_thread=True)
        outcome = runner.run()
    assert outcome.status == status and outcome.exit_code == code
    assert [s for _, s, _ in log.entries if s.startswith("stop")] == ["stop 1", "stop 2"]
    assert outcome.processing["spin_check"]["samples"] >= 7.0 * 200 - 10
    # the chain's thread has ended
    assert {t for t in threading.enumerate() if t.name == "bench-chain"} <= before


def _estimate_rows(rrd) -> dict[str, list[tuple[float, float]]]:
    """(IMU time s, value) of every estimate row of a recording, by entity."""
    from rerun.chunk import RrdReader

    rows: dict[str, list[tuple[float, float]]] = {}
    for chunk in RrdReader(rrd).stream():
        if chunk.is_static or not chunk.entity_path.startswith("/estimates/"):
            continue
        rb = chunk.to_record_batch()
        times = [t.total_seconds() for t in rb.column("imu_time").to_pylist()]
        values = [v[0] for v in rb.column("Scalars:scalars").to_pylist()]
        rows.setdefault(chunk.entity_path, []).extend(zip(times, values))
    return rows


def test_the_recording_logs_a_threaded_chains_estimates_at_the_imu_time_they_refer_to(
        tmp_path):
    """A short self-calibration on the direct backend, its chain fed in line and on a
    thread: the live view gets the thread's state a record late or more, and logs it at
    the IMU time the state refers to, so every estimate row is one of the in-line run's
    rows (the same time, the same value). Where the chain lags by more than a record (the
    direct backend makes samples far faster than real time), only its latest state is
    shown, so there are fewer rows."""
    from bench.live import LiveView

    cfg = settings.load_config(sets=["sim.transport=direct", "sim.batch_samples=50",
                                     *SHORT_SELFCAL_SETS])
    rows = {}
    for threaded in (False, True):
        out = tmp_path / f"threaded-{threaded}"
        live = LiveView(out)
        log = CommandLog()
        with SimHardware(cfg.settings, command_log=log) as hw:
            runner = Runner(self_calibration.build_path(cfg), cfg.settings, hw.imu, hw.table,
                            self_calibration.make_chain(cfg), command_log=log, live=live,
                            chain_thread=threaded)
            assert runner.run().status == "completed"
        live.close()
        rows[threaded] = _estimate_rows(out / "recording.rrd")
    inline, threaded_rows = rows[False], rows[True]
    assert inline.keys() == threaded_rows.keys() and inline
    for entity, got in threaded_rows.items():
        assert set(got) <= set(inline[entity]), entity
        # each state once; how many depends on how far the chain lags (the host's load)
        assert got and len(set(got)) == len(got), entity

"""The procedure runner: drives a Path on a Turntable with IMU time as the clock.

Each batch from the IMU is split at the next event times (a step's ``at_s``, a move's
check time, a recorded table reading, the path's end) and the pieces are handled in
order: the chain is fed (processing is live), the recording is written once an IMU
second has passed (bench/run_monitor.py), then the runner checks each move in position
once its planned end has passed (again every ``RECHECK_S`` until it is) and issues
every Step whose ``at_s`` IMU time has been reached (``set_limits`` then the move). So
a command goes out at the sample where its time is reached, whatever the chunking of
the batches. The table is polled only around moves and for the recording. The runner
never blocks on the table waiting for motion: in simulation the world only advances as
the IMU is read.

Simulated wire runs pass a lockstep ``host_clock`` (drivers/sim/lockstep.py): each piece
advances it by the samples processed, so the world runs a fixed lead ahead and the
table's present depends only on the samples processed (the runner holds its commands
until the next step, ``hold_until``: the world may run further ahead, through the moves
and the dwells); at the end the runner takes in the samples up to the lead too, so the
recording ends at the same sample every run.
Real hardware has none (``host_clock=None``); its stream does not wait for the runner,
so there the chain is fed on a thread of its own (bench/chain_worker.py) and its heavy
steps do not hold up the reads, the commands or a stop.

Safety (architecture.md): every axis the runner enabled or commanded is stopped on
every way out (completion, exception, SIGINT/SIGTERM/SIGHUP, fault) in a ``finally``; an axis
that does not answer is logged and the next one is stopped. Signals only set a flag,
checked after every batch, so a stop is issued within one batch of IMU time.
"""

from __future__ import annotations

import logging
import math
import time
from typing import TYPE_CHECKING

import numpy as np

from bench.chain_worker import ChainWorker
from bench.command_log import CommandLog
from bench.contracts import Chain, LockstepClock, ProgressSink
from bench.errors import EXIT_ABORTED, EXIT_OK, Aborted
from bench.imu_health import beyond_message, first_beyond
from bench.lockstep_reads import read_lockstep, take_lead
from bench.outcome import RunOutcome, classify
from bench.path import Path, Step
from bench.run_monitor import _TOL_S, RunMonitor
from bench.signals import Signals
from bench.table_limits import path_limits
from drivers.errors import DeviceError, DeviceTimeout, ImuSilent, TableError
from drivers.imu.base import Imu, ImuBatch
from drivers.table.base import Axis, AxisStatus, Turntable

if TYPE_CHECKING:
    from bench.live import LiveView
    from bench.settings import Settings

__all__ = ["CommandLog", "RunOutcome", "Runner", "classify", "path_limits"]

log = logging.getLogger("bench.runner")

RECHECK_S = 0.05  # IMU seconds between in-position polls of a move past its planned end


class Runner:
    """Runs one procedure: ``run()`` returns a RunOutcome and never leaves an axis moving."""

    def __init__(self, path: Path, settings: Settings, imu: Imu, table: Turntable,
                 chain: Chain, *,
                 command_log: CommandLog | None = None, progress: ProgressSink | None = None,
                 live: LiveView | None = None, imu_label: str = "IMU",
                 host_clock: LockstepClock | None = None,
                 chain_thread: bool | None = None) -> None:
        self.path = path
        self.settings = settings
        self.imu = imu
        self.table = table
        self.chain = chain
        self.command_log = command_log or CommandLog()
        self.progress = progress
        self.live = live
        self.imu_label = imu_label
        self.host_clock = host_clock  # lockstep clock (simulated wire runs) or None
        self.t_s = 0.0
        self.samples = 0
        self.commanded: list[Axis] = []
        self._pending: dict[Axis, tuple[float, float]] = {}  # axis -> (planned end, target)
        self._check_at: dict[Axis, float] = {}  # axis -> IMU time of its next poll
        self._steps: list[Step] = []  # the path's steps in time order; the next to issue is _i
        self._i = 0
        self._planned: dict[Axis, float] = {}
        # the motion limits each axis was last given (the runner alone commands the table
        # during a run): a move at the same limits sends none
        self._limits: dict[Axis, tuple[float, float]] = {}
        self._received = 0  # IMU samples received (index of the last one + 1)
        self._delivered = 0  # IMU samples handled (lost and invalid slots deliver none)
        self.monitor = RunMonitor(path, imu, table, chain, progress, live)
        self._signals = Signals()
        self._batch_samples: int | None = imu.batch_samples
        # a stream that does not wait for the runner (real hardware: no lockstep clock,
        # no batches made on demand): the chain is fed on a thread of its own, so its
        # heavy steps never leave the runner blind (``chain_thread`` says so explicitly)
        self._worker: ChainWorker | None = None
        self._threaded = host_clock is None and self._batch_samples is None \
            if chain_thread is None else chain_thread

    # -- the run -----------------------------------------------------------------
    def run(self) -> RunOutcome:
        self.path.check(path_limits(self.settings))  # PathLimitError (exit 2) before any motion
        error: BaseException | None = None
        stop_failures: list[str] = []
        if self._threaded:
            self._worker = ChainWorker(self.chain, float(self.settings.imu.rate_hz))
            self.chain = self.monitor.chain = self._worker
        with self._signals:
            try:
                self._execute()
            except BaseException as exc:  # noqa: BLE001 - every way out is recorded
                error = exc
                if isinstance(exc, Exception):  # a failure, not a signal: the recording
                    self._take_lead_after_failure()  # ends where it would every run
            finally:
                stop_failures = self.stop_all()
                self.monitor.log_readings()  # the last ones, read by the stops at the latest
                if self._worker is not None:  # after the stops: feeds what it holds
                    self._worker.close()
                self.monitor.show_end(self.t_s)
        processing = self._processing(error)
        if error is None:
            return RunOutcome("completed", None, EXIT_OK, self.t_s, self.samples, processing,
                              None, stop_failures)
        status, code = classify(error)
        reason = str(error) or type(error).__name__
        if isinstance(error, KeyboardInterrupt):
            reason = f"interrupted at IMU time {self.t_s:.3f} s"
        self._event(f"run {status}: {reason}", "ERROR" if code != EXIT_ABORTED else "WARN")
        return RunOutcome(status, reason, code, self.t_s, self.samples, processing, error,
                          stop_failures)

    def _execute(self) -> None:
        ic = self.settings.imu
        self.imu.configure(float(ic.rate_hz))
        if self.host_clock is not None:
            self.host_clock.begin()  # the stream starts at sample 0, after configuration
        axes = sorted({s.axis for s in self.path.steps})
        for axis in axes:
            self.commanded.append(axis)  # enabled means it may move: stop it on the way out
            self.table.enable(axis)
            self._planned[axis] = self.table.status(axis).position_deg
        steps = sorted(self.path.steps, key=lambda s: s.at_s)
        duration = self.path.duration_s
        silence_s = float(ic.silence_s)
        self._steps, self._i = steps, 0
        self._last_data = time.monotonic()
        self._event(f"start {self.path.name}: {len(steps)} moves over {duration:g} s")
        self._issue_due()  # steps at 0 s go out before the first sample, not a batch later
        self._hold(duration)
        while True:
            if self._signals.received:
                raise Aborted(f"stopped by {self._signals.received} at IMU time "
                              f"{self.t_s:.3f} s")
            self._align_read(duration)
            try:
                batch = self._read(silence_s)
            except EOFError:
                if self.t_s >= duration:
                    break
                raise DeviceError(f"{self.imu_label}: stream ended at IMU time "
                                  f"{self.t_s:.3f} s, before the path's end "
                                  f"{duration:g} s") from None
            if len(batch):
                self._received = int(batch.index[-1]) + 1
                if self._handle(batch, duration):
                    break
        self._event(f"path {self.path.name} completed at IMU time {self.t_s:.3f} s")
        self._take_lead()
        if self._worker is not None:
            self._worker.drain()  # the chain's own error fails the run here, as when fed

    def _read(self, silence_s: float) -> ImuBatch:
        """One IMU read (maybe empty), with the silence check: on the wall clock for real
        hardware; in a lockstep simulation on the simulated device's own time."""
        if self.host_clock is not None:
            return read_lockstep(self.imu, self.host_clock, self._signals, self._received,
                                 silence_s, self.imu_label, self.t_s)
        try:
            batch = self.imu.read(timeout_s=silence_s)
        except ImuSilent:
            raise ImuSilent(f"{self.imu_label} silent for more than {silence_s:g} s "
                            f"at IMU time {self.t_s:.3f} s") from None
        now = time.monotonic()
        if len(batch):
            self._last_data = now
        elif now - self._last_data > silence_s:
            raise ImuSilent(f"{self.imu_label} gave no valid sample for more than "
                            f"{silence_s:g} s at IMU time {self.t_s:.3f} s")
        return batch

    def _handle(self, batch: ImuBatch, duration_s: float) -> bool:
        """Handle a batch piece by piece, each ending at the next event; True once the
        path is done (the rest of the batch lies beyond it and is not processed)."""
        times = batch.time_s
        start, n = 0, len(batch)
        while start < n:
            stop = n
            event = self._next_event_s(duration_s)
            if event is not None:
                k = int(np.searchsorted(times, event - _TOL_S, side="left"))
                stop = min(max(k, start) + 1, n)
            piece = batch if (start, stop) == (0, n) else batch.select(slice(start, stop))
            self._health_trip(piece, times[start:stop], duration_s)
            if self.host_clock is not None:
                # before the chain runs, so the emulator makes the next samples meanwhile;
                # a command below acts at the horizon of exactly this many samples
                self.host_clock.advance(int(piece.index[-1]) + 1)
            # the recording's table reading goes out now, logged at this piece's end
            self.command_log.t_s = float(times[stop - 1])
            self.monitor.prepare(self.command_log.t_s, self.commanded)
            self._consume(piece, times[start:stop], duration_s)
            self.monitor.update(self.t_s, self.commanded)
            self._check_moves()
            self._issue_due()
            self._hold(duration_s)
            if self.t_s >= duration_s - _TOL_S and self._i == len(self._steps) \
                    and not self._pending:
                return True
            start = stop
        return False

    def _next_event_s(self, duration_s: float) -> float | None:
        """The first IMU time after now at which the runner has something to do."""
        events = [duration_s, *self._check_at.values()]
        if self._i < len(self._steps):
            events.append(self._steps[self._i].at_s)
        cut_s = self.monitor.next_cut_s(self.commanded)
        if cut_s is not None:
            events.append(cut_s)
        ahead = [e for e in events if e > self.t_s + _TOL_S]
        return min(ahead) if ahead else None

    def _hold(self, duration_s: float) -> None:
        """Lockstep: no move goes out before the next step's first possible sample,
        ceil((at_s - tol) x rate), or the path's end, so the world may run ahead until
        then, through a move under way as through a rest (one less for rounding;
        lockstep.py): only the stop of an abort could change the motion before then,
        and not even that once every move is verified in position (at rest)."""
        if self.host_clock is not None:
            due_s = self._steps[self._i].at_s if self._i < len(self._steps) else duration_s
            rate = float(self.imu.rate_hz)
            self.host_clock.hold_until(math.ceil((due_s - _TOL_S) * rate) - 1,
                                       at_rest=not self._pending)

    def _issue_due(self) -> None:
        steps = self._steps
        while self._i < len(steps) and steps[self._i].at_s <= self.t_s + _TOL_S:
            if steps[self._i].axis in self._pending:
                break  # the previous move on that axis is not verified yet
            self._issue(steps[self._i])
            self._i += 1

    def _take_lead(self) -> None:
        """Lockstep only: read the samples the world ran ahead (bench/lockstep_reads.py)."""
        if self.host_clock is not None:
            self._received = take_lead(self.imu, self.host_clock, self._signals,
                                       self._received)

    def _take_lead_after_failure(self) -> None:
        """``_take_lead`` after a failure, so a simulated recording does not end wherever
        the last read stopped; a read that fails here leaves it as it is."""
        try:
            self._take_lead()
        except Exception:  # noqa: BLE001 - the run's own failure is the one to report
            pass

    def _align_read(self, duration_s: float) -> None:
        """A source that makes samples on demand (``batch_samples``: the direct backend)
        is asked to end its next batch at the next event, so steps go out on time
        (a late step would delay every back-to-back step after it) and the world is
        commanded at the IMU time of the command."""
        if self._batch_samples is None:
            return
        event = self._next_event_s(duration_s)
        n = self._batch_samples
        if event is not None:
            to_event = int(np.ceil((event - self.t_s) * float(self.imu.rate_hz) - 1e-6))
            n = max(1, min(n, to_event))
        self.imu.batch_samples = n

    def _consume(self, batch: ImuBatch, times: np.ndarray, duration_s: float) -> None:
        """Feed the chain (only samples inside the path), track time and health;
        ``times`` are the batch's sample times."""
        self.t_s = float(times[-1])
        self.command_log.t_s = self.t_s
        fed = batch if self.t_s <= duration_s + _TOL_S \
            else batch.select(times <= duration_s + _TOL_S)
        if len(fed):
            self.chain.feed(fed)
            self.samples += len(fed)
        if self.live is not None:
            self.live.log_imu(batch)
        self._delivered += len(batch)

    def _health_trip(self, piece: ImuBatch, times: np.ndarray, duration_s: float) -> None:
        """Stop the run at the first sample of ``piece`` beyond the lost-or-invalid
        tolerance (bench/imu_health.py): the samples before it are processed, the
        lockstep lead is taken in (the raw recording and the driver's counts end where
        they would for any read sizes), then the fault is raised."""
        ic = self.settings.imu
        beyond = first_beyond(piece.index, self._delivered, ic.max_lost_samples,
                              ic.max_lost_fraction)
        if beyond is None:
            return
        j, missing = beyond
        slot = int(piece.index[j]) + 1
        if self.host_clock is not None:
            self.host_clock.advance(slot)
        if j:
            self._consume(piece.select(slice(0, j)), times[:j], duration_s)
        self.t_s = self.command_log.t_s = float(times[j])
        self._take_lead()
        raise DeviceError(beyond_message(self.imu_label, missing, slot, self.t_s,
                                         ic.max_lost_samples, ic.max_lost_fraction,
                                         self.imu.health,
                                         self._received / float(self.imu.rate_hz)))

    def _issue(self, step: Step) -> None:
        axis = step.axis
        self._event(f"axis {int(axis)} {step.command} {step.value_deg:g} deg "
                    f"(planned {step.at_s:g} s)")
        limits = (float(step.max_rate_deg_s), float(step.max_accel_deg_s2))
        if self._limits.get(axis) != limits:
            self._limits.pop(axis, None)  # unknown until the table has taken both
            self.table.set_limits(axis, *limits)
            self._limits[axis] = limits
        start = self._planned[axis]
        if step.command == "move_by":
            target = start + step.value_deg
            self.table.move_by(axis, step.value_deg)
        else:
            target = step.value_deg
            self.table.move_to(axis, step.value_deg)
        self._planned[axis] = target
        end = self.t_s + step.duration_s(start)
        self._pending[axis] = (end, target)
        self._check_at[axis] = end

    def _check_moves(self) -> None:
        """Poll each axis whose move should have ended; verify it is in position, else
        poll it again ``RECHECK_S`` later (IMU time: the same samples every run)."""
        tc = self.settings.table
        for axis, (end, target) in list(self._pending.items()):
            if self.t_s < self._check_at[axis] - _TOL_S:
                continue
            st = self.table.status(axis)
            self._log_axis(axis, target, st)
            if st.state == "Fault" or st.interlock != "Closed":
                raise TableError(f"table axis {int(axis)}: {st.state} (code {st.fault_code}, "
                                 f"interlock {st.interlock}) at IMU time {self.t_s:.3f} s",
                                 st.fault_code or None)
            late = self.t_s - end
            if st.settled and abs(st.position_deg - target) <= tc.position_tolerance_deg:
                del self._pending[axis], self._check_at[axis]
                continue
            self._check_at[axis] = self.t_s + RECHECK_S
            if late > tc.settle_timeout_s:
                raise DeviceTimeout(
                    f"table axis {int(axis)} not in position {late:.2f} s after the planned "
                    f"end of its move (state {st.state}, at {st.position_deg:.4f} deg, "
                    f"target {target:.4f} deg) at IMU time {self.t_s:.3f} s")

    def stop_all(self) -> list[str]:
        """Stop every commanded axis; log and skip one that does not answer."""
        failures = []
        for axis in self.commanded:
            try:
                self.table.stop(axis)
                self._event(f"axis {int(axis)} stopped at IMU time {self.t_s:.3f} s")
            except Exception as exc:  # noqa: BLE001 - carry on to the next axis
                msg = f"axis {int(axis)} did not stop: {exc}"
                log.error(msg)
                self._event(msg, "ERROR")
                failures.append(msg)
        return failures

    def _processing(self, error: BaseException | None) -> dict:
        try:
            return dict(self.chain.result())
        except Exception as exc:  # noqa: BLE001 - partial data may not give a result
            if error is None:
                raise
            log.warning("no processing result after %s: %s", type(error).__name__, exc)
            return {}

    def _event(self, text: str, level: str = "INFO") -> None:
        log.info(text)
        if self.live is not None:
            self.live.log_event(self.t_s, text, level)

    def _log_axis(self, axis: Axis, target: float, st: AxisStatus) -> None:
        if self.live is not None:
            self.live.log_table(self.t_s, int(axis), target, st.position_deg, st.rate_deg_s)

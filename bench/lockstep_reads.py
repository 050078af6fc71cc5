"""The runner's IMU reads in a lockstep simulation (drivers/sim/lockstep.py): silence
judged on the simulated device's own time, and the lead taken in at the end, so that
neither depends on how busy the host is."""

from __future__ import annotations

import time

from bench.contracts import LockstepClock
from bench.signals import Signals
from drivers.errors import ImuSilent
from drivers.imu.base import Imu, ImuBatch
from drivers.replies import SIM_BACKSTOP_S, SIM_POLL_S


def read_lockstep(imu: Imu, clock: LockstepClock, signals: Signals, received: int,
                  silence_s: float, label: str, t_s: float) -> ImuBatch:
    """Read until samples come (``received``: the samples had so far). A busy host only
    delays them; the device is silent when the simulation stands still for want of the
    host (``stalled_samples``: the emulator has produced up to the horizon and every
    byte it sent is here and processed): then simulated time passes, and beyond
    ``silence_s`` of it with no valid sample the IMU is silent. A device that does
    nothing at all for ``SIM_BACKSTOP_S`` of wall time is silent too."""
    limit = silence_s * float(imu.rate_hz)
    mark: tuple[int, int, int] | None = None  # asked once a read has come back empty
    since = time.monotonic()
    while not signals.received:
        try:
            batch = imu.read(timeout_s=SIM_POLL_S)
        except ImuSilent:
            batch = ImuBatch.empty(imu.rate_hz)
        if len(batch):
            if int(batch.index[0]) - received > limit:  # a gap in IMU time
                raise ImuSilent(f"{label} silent for more than {silence_s:g} s "
                                f"at IMU time {t_s:.3f} s")
            return batch
        produced = clock.stalled_samples(imu.health.bytes_received)
        if produced is not None:
            gap = produced - received
            if gap > limit:
                raise ImuSilent(f"{label} silent for more than {silence_s:g} s "
                                f"at IMU time {t_s:.3f} s")
            clock.let_time_pass(int(limit - gap) + 1)
        now, now_mark = time.monotonic(), clock.progress_mark()
        if now_mark != mark:
            mark, since = now_mark, now
        elif now - since > SIM_BACKSTOP_S:
            raise ImuSilent(f"{label}: the simulated IMU did nothing for "
                            f"{SIM_BACKSTOP_S:g} s of wall time at IMU time {t_s:.3f} s")
    return ImuBatch.empty(imu.rate_hz)


def take_lead(imu: Imu, clock: LockstepClock, signals: Signals, received: int) -> int:
    """Read the samples the world was allowed to run ahead of the host (up to the
    clock's horizon, which no longer moves), so the raw recording ends at the same
    sample every run; returns the samples had then. They lie beyond what the runner
    processes."""
    end = clock.end_samples()
    mark, since = clock.progress_mark(), time.monotonic()
    while received < end and not signals.received:
        try:
            batch = imu.read(timeout_s=SIM_POLL_S)
        except ImuSilent:
            batch = ImuBatch.empty(imu.rate_hz)
        except EOFError:
            return received
        if len(batch):
            received = int(batch.index[-1]) + 1
            continue
        if clock.stalled_samples(imu.health.bytes_received) is not None:
            return received  # all the device made is here: the rest was not sent
        now, now_mark = time.monotonic(), clock.progress_mark()
        if now_mark != mark:
            mark, since = now_mark, now
        elif now - since > SIM_BACKSTOP_S:
            return received
    return received

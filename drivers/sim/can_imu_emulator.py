"""The can-imu emulator: a simulated ``World``'s samples as can-imu frames on a python-can
bus (``can://virtual/<channel>`` in one process, ``can://link/<name>`` from a run's
device process, ``can://udp_multicast/<group>`` across processes), from a thread.
Pacing, lockstep and faults as in ``drivers.sim.imu_emulator``.
"""

from __future__ import annotations

import time
from typing import Protocol

import numpy as np

from drivers.can_bus import open_bus, send_frames
from drivers.can_link import LinkClosed
from drivers.errors import UsageError
from drivers.imu import can_imu_codec
from drivers.sim.imu_faults import Faulter, ImuFaults
from drivers.sim.imu_server import ImuServer

# Unread frames an in-process reader may have queued (1024 samples: 5 s at 200 Hz, the
# lockstep hold's reach): in lockstep the host clock bounds the stream, this bounds the
# queue; batches stay large, so the reader and the emulator do not take turns per 0.25 s
BACKLOG_CAN_FRAMES = 3 * 1024


class FrameBacklog(Protocol):
    """An in-process reader's queue of frames received and not yet read
    (``CanImu`` on a block bus)."""

    def pending_frames(self) -> int: ...

    def wait_pending_at_most(self, frames: int, timeout_s: float) -> None: ...


class CanImuServer(ImuServer):
    """Serves can-imu frames on a python-can bus from a thread."""

    def __init__(self, world, url: str = "can://virtual/imu", *, speed: float | None = None,
                 faults: ImuFaults | None = None, seconds: float | None = None,
                 base_id: int = can_imu_codec.DEFAULT_BASE_ID, host_clock=None) -> None:
        super().__init__("imu-can")
        self.world, self.url = world, url
        self.speed = 1.0 if speed is None else float(speed)
        self.unpaced = speed is None
        # CAN has no flow control. A reader in the same process may set ``backlog``
        # (e.g. the ``CanImu``); with ``speed=None`` the server then runs as fast as
        # that reader reads, at most BACKLOG_CAN_FRAMES ahead, waiting for it to read.
        self.backlog: FrameBacklog | None = None
        if self.speed <= 0:
            raise UsageError(f"--speed {speed}: expected a positive factor")
        self.rate_hz = float(world.rate_hz)
        self.faults = faults or ImuFaults()
        self._faulter = Faulter(self.faults, self.rate_hz, header_len=0, protocol="can-imu")
        self._encoder = can_imu_codec.Encoder(base_id)
        self.seconds = seconds
        self.host_clock = host_clock  # lockstep HostClock, or None (free running)
        # lockstep on a virtual bus: each frame carries its sample's simulated time
        # (the end of its slot), not the wall clock, so a recording is the same every run
        self._sim_stamps = host_clock is not None and url.startswith(("can://virtual/",
                                                                       "can://link/"))
        self._bus = open_bus(url, **({"preserve_timestamps": True} if self._sim_stamps
                                     else {}))

    def _warm(self) -> None:
        self.world.step(0)  # load the world kernel before frames are due

    def _release(self) -> None:
        try:
            self._bus.shutdown()
        except Exception:  # noqa: BLE001 - a bus that fails to shut down is already gone
            pass

    def _run(self) -> None:
        limit = None if self.seconds is None else int(round(self.seconds * self.rate_hz))
        sent, t0 = 0, time.monotonic()
        if self.host_clock is not None:
            self.host_clock.set_stream_start(self.world.sample_index)
            self.host_clock.set_silence(self._faulter.silent_slots())
        try:
            while not self._stop.is_set() and (limit is None or sent < limit):
                backlog = self.backlog if self.unpaced else None
                if backlog is not None:
                    due = (BACKLOG_CAN_FRAMES - backlog.pending_frames()) // 3
                    if due <= 0:  # the reader is a whole backlog behind: until it reads
                        backlog.wait_pending_at_most(BACKLOG_CAN_FRAMES - 3, 0.05)
                        continue
                elif self.unpaced and self.host_clock is not None:
                    due = 1024  # lockstep: the clock bounds the stream, a full link holds it
                else:
                    due = int((time.monotonic() - t0) * self.rate_hz * self.speed) - sent
                if limit is not None:
                    due = min(due, limit - sent)
                if due > 0 and self.host_clock is not None:
                    due = min(due, self.host_clock.claim(self.world.sample_index))
                    if due <= 0:
                        continue          # waited on the host clock
                if due <= 0:
                    time.sleep(0.001)
                    continue
                n = min(due, 1024)
                s = self.world.step(n)
                ids, data = self._encoder.encode_frames(s.dtheta_rad, s.dv_mps)
                sent += n
                slots = np.repeat(s.index, 3)
                slots, data, with_ids = self._faulter.bad_samples(slots, data, ids)
                assert with_ids is not None
                ids = with_ids
                rows, keep = self._faulter.apply(slots, data)
                ids = ids[keep]
                stamps = (slots[keep] + 1) / self.rate_hz if self._sim_stamps \
                    else np.zeros(len(ids))
                try:
                    send_frames(self._bus, ids, rows, stamps)
                except LinkClosed:  # the bench has closed its end: nobody to serve
                    break
                if self.host_clock is not None:
                    self.host_clock.note_produced(self.world.sample_index, 8 * len(ids))
        finally:
            self.finished.set()

"""``CanImu``: the IMU driver for the can-imu frame set on any python-can interface,
``can://<iface>/<channel>`` (``can://socketcan/can0``, ``can://virtual/bench``,
``can://udp_multicast/239.74.163.2``), opened by ``drivers.can_bus.open_bus``.

A ``can.Notifier`` puts received frames in a ``BufferedReader``; ``read`` hands the
frames to ``raw_sink.write_can_frames`` before decoding them with
``can_imu_codec.Decoder``. On a block bus (``can://virtual/``, drivers/can_bus.py) the
frames come as arrays and go to ``raw_sink.write_can_block`` and the decoder as they
are; so are those of the bench's link to its simulated devices (``can://link/``,
drivers/can_link.py), which holds them in its socket. The rate cannot be asked on this
bus, so it comes from configuration.
"""

from __future__ import annotations

import time

import can

from drivers.can_bus import BLOCK_BUSES, BlockVirtualBus, open_bus, parse_can_url
from drivers.can_frames import FrameBlock, messages_of
from drivers.errors import ImuSilent, UsageError
from drivers.imu import can_imu_codec
from drivers.imu.base import DecodingImu, ImuBatch
from drivers.imu.rates import rate_problem

DEFAULT_RATE_HZ = 200.0
MAX_FRAMES_PER_READ = 3000  # one read hands at most this many frames on (5 s at 200 Hz)


class CanImu(DecodingImu):
    """A can-imu IMU on a python-can bus; see the module docstring."""

    protocol = "can-imu"
    _decoder: can_imu_codec.Decoder

    def __init__(self, url: str, rate_hz: float | None = None, raw_sink=None,
                 base_id: int = can_imu_codec.DEFAULT_BASE_ID) -> None:
        parse_can_url(url)
        self.url = url
        self._rate = float(rate_hz or DEFAULT_RATE_HZ)
        self.raw_sink = raw_sink
        self.base_id = base_id
        self._decoder = can_imu_codec.Decoder(self._rate, base_id)
        self._bus: can.BusABC | None = None
        self._reader: can.BufferedReader | None = None
        self._notifier: can.Notifier | None = None

    def open(self) -> None:
        if self._bus is not None:
            return
        self._bus = open_bus(self.url)
        if not isinstance(self._bus, BLOCK_BUSES):
            # a kernel socket's queue is bounded: a thread keeps it drained while the host
            # computes (the in-process virtual bus queues without bound: read it directly)
            self._reader = can.BufferedReader()
            self._notifier = can.Notifier(self._bus, [self._reader], timeout=0.05)

    def close(self) -> None:
        notifier, bus = self._notifier, self._bus
        self._notifier = self._bus = self._reader = None
        if notifier is not None:
            notifier.stop()
        if bus is not None:
            bus.shutdown()

    def pending_frames(self) -> int:
        """Frames received and not yet read (for an in-process emulator's backpressure)."""
        if isinstance(self._bus, BlockVirtualBus):
            return self._bus.pending()
        return self._reader.buffer.qsize() if self._reader is not None else 0

    def wait_pending_at_most(self, frames: int, timeout_s: float) -> None:
        """Wait until at most ``frames`` are received and unread, or ``timeout_s``."""
        if isinstance(self._bus, BlockVirtualBus):
            self._bus.wait_pending_at_most(frames, timeout_s)
        elif self.pending_frames() > frames:
            time.sleep(min(timeout_s, 0.001))

    def configure(self, rate_hz: float | None = None) -> float:
        if rate_hz is not None:
            problem = rate_problem("can-imu", rate_hz)
            if problem:
                raise UsageError(f"IMU rate {rate_hz} Hz: {problem}")
            self._rate = float(rate_hz)
            self._decoder = can_imu_codec.Decoder(self._rate, self.base_id)
        return self._rate

    def _receive(self, timeout_s: float) -> list[can.Message] | FrameBlock:
        if isinstance(self._bus, BLOCK_BUSES):
            items = self._bus.take(timeout_s, MAX_FRAMES_PER_READ)
            block = FrameBlock.join(items)
            return block if block is not None else messages_of(items)
        assert self._reader is not None
        first = self._reader.get_message(timeout=timeout_s)
        if first is None:
            return []
        msgs = [first]
        deadline = time.monotonic() + 0.01
        while len(msgs) < MAX_FRAMES_PER_READ and time.monotonic() < deadline:
            m = self._reader.get_message(timeout=0.0)
            if m is None:
                break
            msgs.append(m)
        return msgs

    def read(self, timeout_s: float = 0.5) -> ImuBatch:
        if self._bus is None:
            self.open()
        frames = self._receive(timeout_s)
        if not len(frames):
            raise ImuSilent(f"IMU bus '{self.url}': no frame for {timeout_s:g} s; expected "
                            f"can-imu frames at {self._rate:g} Hz")
        if isinstance(frames, FrameBlock):
            if self.raw_sink is not None:
                self.raw_sink.write_can_block(frames)
            return self._decoder.feed_block(frames)
        if self.raw_sink is not None:
            self.raw_sink.write_can_frames(frames)
        return self._decoder.feed(frames)

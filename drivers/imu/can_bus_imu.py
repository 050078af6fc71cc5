"""``CanImu``: the can-imu frame set on any python-can interface, ``can://<iface>/<channel>``
(``can://socketcan/can0``, ``can://virtual/bench``, ``can://udp_multicast/239.74.163.2``).

A ``can.Notifier`` puts received frames in a ``BufferedReader``; ``read`` hands every
frame to ``raw_sink.write_can`` before decoding. The rate cannot be asked on this bus, so
it comes from configuration.

``open_bus`` is the one way the drivers open a bus. On ``udp_multicast`` (across
processes, docs/protocols.md) it makes the socket hear its own group only and gives it a
deep receive queue.
"""

from __future__ import annotations

import os
import socket
import sys
import time

import can

from drivers.errors import DeviceNotFound, ImuSilent, UsageError
from drivers.imu import canimu
from drivers.imu.base import Imu, ImuBatch, ImuHealth

DEFAULT_RATE_HZ = 200.0

# Linux socket options that Python's socket module does not name. Their default (1) makes a
# socket bound to a port hear every group any socket on the host joined on that port.
_IP_MULTICAST_ALL = 49
_IPV6_MULTICAST_ALL = 29
# Receive queue of a udp_multicast bus (the kernel caps it at net.core.rmem_max). With the
# default ~200 KiB a reader stalled 1.5 s at 200 Hz lost ~120 samples, unseen: the 4-bit
# counter hides gaps of 16 or more (tests/hil/test_can_cross_process.py).
UDP_RCVBUF_BYTES = 4 << 20


def parse_can_url(url: str) -> tuple[str, str]:
    """``can://<interface>/<channel>`` -> (interface, channel)."""
    if not url or not url.startswith("can://") or "/" not in url[6:]:
        raise UsageError(f"CAN port '{url}': expected can://<interface>/<channel>, "
                         "for example can://virtual/bench")
    interface, _, channel = url[6:].partition("/")
    if not interface or not channel:
        raise UsageError(f"CAN port '{url}': expected can://<interface>/<channel>")
    return interface, channel


def open_bus(url: str, **kwargs) -> can.BusABC:
    """Open the python-can bus named by a ``can://`` URL; one-line error if it fails."""
    interface, channel = parse_can_url(url)
    if interface not in can.VALID_INTERFACES:
        raise UsageError(f"CAN port '{url}': unknown interface '{interface}'; expected one "
                         f"of {', '.join(sorted(can.VALID_INTERFACES))}")
    try:
        if interface == "virtual":
            kwargs.setdefault("receive_own_messages", False)
        bus = can.Bus(interface=interface, channel=channel, **kwargs)
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise DeviceNotFound(f"CAN port '{url}': cannot open ({reason})") from None
    if interface == "udp_multicast":
        _tune_udp_multicast(bus)
    return bus


def _tune_udp_multicast(bus: can.BusABC) -> None:
    """Own group only (two benches on one host with two groups must not hear each other)
    and a deep receive queue. Linux only; an older kernel without the option is left as is."""
    if not sys.platform.startswith("linux"):
        return
    sock = socket.socket(fileno=os.dup(bus.fileno()))  # same socket, our own descriptor
    try:
        if sock.family == socket.AF_INET:
            sock.setsockopt(socket.IPPROTO_IP, _IP_MULTICAST_ALL, 0)
        else:
            sock.setsockopt(socket.IPPROTO_IPV6, _IPV6_MULTICAST_ALL, 0)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, UDP_RCVBUF_BYTES)
    except OSError:
        pass
    finally:
        sock.close()


class CanImu(Imu):
    """A can-imu IMU on a python-can bus; see the module docstring."""

    protocol = "can-imu"

    def __init__(self, url: str, rate_hz: float | None = None, raw_sink=None,
                 base_id: int = canimu.DEFAULT_BASE_ID) -> None:
        parse_can_url(url)
        self.url = url
        self._rate = float(rate_hz or DEFAULT_RATE_HZ)
        self.raw_sink = raw_sink
        self.base_id = base_id
        self._decoder = canimu.Decoder(self._rate, base_id)
        self._bus: can.BusABC | None = None
        self._reader: can.BufferedReader | None = None
        self._notifier: can.Notifier | None = None

    @property
    def rate_hz(self) -> float:
        return self._rate

    @property
    def health(self) -> ImuHealth:
        return self._decoder.health

    def open(self) -> None:
        if self._bus is not None:
            return
        self._bus = open_bus(self.url)
        self._reader = can.BufferedReader()
        self._notifier = can.Notifier(self._bus, [self._reader], timeout=0.05)

    def close(self) -> None:
        notifier, bus = self._notifier, self._bus
        self._notifier = self._bus = None
        if notifier is not None:
            notifier.stop()
        if bus is not None:
            bus.shutdown()

    def pending_frames(self) -> int:
        """Frames received and not yet read (for an in-process emulator's backpressure)."""
        return self._reader.buffer.qsize() if self._reader is not None else 0

    def configure(self, rate_hz: float | None = None) -> float:
        if rate_hz is not None:
            if not 100 <= float(rate_hz) <= 1000:
                raise UsageError(f"IMU rate {rate_hz} Hz: expected 100 to 1000")
            self._rate = float(rate_hz)
            self._decoder = canimu.Decoder(self._rate, self.base_id)
        return self._rate

    def read(self, timeout_s: float = 0.5) -> ImuBatch:
        if self._bus is None:
            self.open()
        assert self._reader is not None  # opened with the bus
        first = self._reader.get_message(timeout=timeout_s)
        if first is None:
            raise ImuSilent(f"IMU bus '{self.url}': no frame for {timeout_s:g} s; expected "
                            f"can-imu frames at {self._rate:g} Hz")
        msgs = [first]
        deadline = time.monotonic() + 0.01
        while time.monotonic() < deadline:
            m = self._reader.get_message(timeout=0.0)
            if m is None:
                break
            msgs.append(m)
        if self.raw_sink is not None:
            for m in msgs:
                self.raw_sink.write_can(m)
        return self._decoder.feed(msgs)

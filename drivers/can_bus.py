"""The one way the drivers (and the simulated CAN devices) open a CAN bus: a
``can://<interface>/<channel>`` URL on any python-can interface (``can://socketcan/can0``,
``can://virtual/bench``, across processes ``can://udp_multicast/239.74.163.2``), and
the bench's own link to its simulated devices' process, ``can://link/<name>``
(drivers/can_link.py).

``udp_multicast`` (docs/protocols.md) carries CAN frames as UDP datagrams to a multicast
group, so two processes on one host share a bus without a vcan module. It stays on the
host: python-can's own socket binds every address and joins its group on whatever
interface the default route names (the LAN), so we open the group ourselves: bound to
the group address (nothing but that group's datagrams is received), joined on the
loopback interface only, sent out of it with a TTL of 0 (a datagram never leaves the
host), hearing its own group only (Linux ``IP_MULTICAST_ALL`` = 0: by default a socket
bound to the port hears every group any process joined on it), with a deep receive
queue. The UDP port is python-can's ``port`` option, from its own configuration. The
group is IPv4 (239.0.0.0/8): the loopback interface carries no IPv6 multicast.

``virtual`` (one process) is python-can's virtual bus, on the same channels as any other
VirtualBus, with blocks (``BlockVirtualBus``). A sender hands it many standard 8-byte
frames as arrays (``send_arrays``); a receiver that is a BlockVirtualBus gets them as one
``FrameBlock`` in its queue and takes them as arrays (``take``), any other receiver gets
its own python-can Messages, and ``recv`` hands Messages out of a block one by one. So
Messages are made only for a reader that asks for them (python-can deep-copies every
frame once per receiver, which costs more than the whole decode). ``send_frames`` sends
a block where the bus takes one, and one frame at a time elsewhere.
"""

from __future__ import annotations

import collections
import queue
import socket
import sys
import time
from collections.abc import Sequence
from typing import Any

import can
import numpy as np
from can.interfaces.udp_multicast.bus import GeneralPurposeUdpMulticastBus, UdpMulticastBus
from can.interfaces.udp_multicast.utils import is_msgpack_installed
from can.interfaces.virtual import VirtualBus

from drivers.can_frames import FrameBlock
from drivers.can_link import LinkBus
from drivers.errors import DeviceNotFound, UsageError

# How long a canopen notifier thread waits for a frame before it looks whether it is to
# stop: it bounds a network's close (canopen.Network.NOTIFIER_CYCLE); a poll every 10 ms
# costs nothing while frames come, and a bench closes its networks once a run.
NOTIFIER_POLL_S = 0.01
# Linux socket options that Python's socket module does not name.
_IP_MULTICAST_ALL = 49
_SO_TIMESTAMPNS = 35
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


def open_bus(url: str, **kwargs: Any) -> can.BusABC:
    """Open the python-can bus named by a ``can://`` URL; one-line error if it fails."""
    interface, channel = parse_can_url(url)
    if interface == "link":  # to the simulated devices' process (drivers/can_link.py)
        try:
            return LinkBus(channel, **kwargs)
        except can.CanInitializationError as exc:
            raise DeviceNotFound(f"CAN port '{url}': cannot open ({exc})") from None
    if interface not in can.VALID_INTERFACES:
        raise UsageError(f"CAN port '{url}': unknown interface '{interface}'; expected one "
                         f"of {', '.join(sorted(can.VALID_INTERFACES))}")
    if interface == "udp_multicast":
        _check_ipv4_group(url, channel)
    try:
        if interface == "udp_multicast":
            return _open_loopback_multicast(channel, kwargs)
        if interface == "virtual":
            kwargs.setdefault("receive_own_messages", False)
            return BlockVirtualBus(channel=channel, **kwargs)
        return can.Bus(interface=interface, channel=channel, **kwargs)
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        cause = exc.__cause__
        if cause is not None and str(cause):
            reason += f": {str(cause).splitlines()[0]}"
        raise DeviceNotFound(f"CAN port '{url}': cannot open ({reason})") from None


def _check_ipv4_group(url: str, channel: str) -> None:
    try:
        socket.inet_aton(channel)
        ipv4 = channel.count(".") == 3 and 224 <= int(channel.split(".")[0]) <= 239
    except (OSError, ValueError):
        ipv4 = False
    if not ipv4:
        raise UsageError(f"CAN port '{url}': expected an IPv4 multicast group such as "
                         "239.74.163.2 (the bus stays on the loopback interface, which "
                         "carries no IPv6 multicast)")


def _open_loopback_multicast(channel: str, kwargs: dict) -> can.BusABC:
    cfg = can.util.load_config(config={"interface": "udp_multicast", "channel": channel,
                                       **kwargs})
    cfg.pop("interface", None)
    return LoopbackMulticastBus(cfg.pop("channel", channel), **cfg)


class _LoopbackGroup(GeneralPurposeUdpMulticastBus):
    """python-can's multicast socket handler with a socket that stays on the host."""

    def _create_socket(self, address_family: socket.AddressFamily) -> socket.socket:
        sock = socket.socket(address_family, socket.SOCK_DGRAM)
        try:
            _configure_loopback(sock, self.group, self.port)
            try:
                sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
                self.timestamp_nanosecond = True
            except OSError:
                self.timestamp_nanosecond = False
            return sock
        except OSError as error:
            sock.close()
            raise can.CanInitializationError(
                f"could not open multicast group {self.group} on the loopback interface: "
                f"{error.strerror or error}") from error


def _configure_loopback(sock: socket.socket, group: str, port: int) -> None:
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    if hasattr(socket, "SO_REUSEPORT"):
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, UDP_RCVBUF_BYTES)
    except OSError:
        pass
    loopback = socket.inet_aton("127.0.0.1")
    sock.bind((group, port))
    sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, loopback)
    sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 0)
    sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
    sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
                    socket.inet_aton(group) + loopback)
    if sys.platform.startswith("linux"):
        sock.setsockopt(socket.IPPROTO_IP, _IP_MULTICAST_ALL, 0)


class LoopbackMulticastBus(UdpMulticastBus):
    """python-can's ``udp_multicast`` bus on a socket that stays on the host (module
    docstring); the same datagrams, so it talks to any udp_multicast bus on the host."""

    def __init__(self, channel: str = UdpMulticastBus.DEFAULT_GROUP_IPv4, port: int = 43113,
                 hop_limit: int = 0, receive_own_messages: bool = False, fd: bool = True,
                 **kwargs: Any) -> None:
        is_msgpack_installed()
        if receive_own_messages:
            raise can.CanInterfaceNotImplementedError(
                "receiving own messages is not implemented on udp_multicast")
        can.BusABC.__init__(self, channel, **kwargs)
        self._multicast = _LoopbackGroup(channel, int(port), int(hop_limit))
        self._can_protocol = can.CanProtocol.CAN_FD if fd else can.CanProtocol.CAN_20


_SLOTS = ("arbitration_id", "bitrate_switch", "data", "dlc", "error_state_indicator",
          "is_error_frame", "is_extended_id", "is_fd", "is_remote_frame")


def _copy_for(msg: can.Message, timestamp: float, channel: Any, is_rx: bool) -> can.Message:
    """A receiver's own copy of a frame (its data is a new bytearray)."""
    c = object.__new__(can.Message)
    for name in _SLOTS:
        object.__setattr__(c, name, getattr(msg, name))
    c.data = bytearray(msg.data)
    c.timestamp, c.channel, c.is_rx = timestamp, channel, is_rx
    return c


class _BlockQueue(queue.Queue):
    """A receiver's queue of Messages and FrameBlocks that counts the frames in it."""

    def _init(self, maxsize: int) -> None:
        super()._init(maxsize)
        self.frames = 0

    def _put(self, item: Any) -> None:
        self.queue.append(item)
        self.frames += len(item) if isinstance(item, FrameBlock) else 1

    def _get(self) -> Any:
        item = self.queue.popleft()
        self.frames -= len(item) if isinstance(item, FrameBlock) else 1
        return item


class BlockVirtualBus(VirtualBus):
    """python-can's virtual bus, moving frames in blocks (module docstring)."""

    def __init__(self, channel: Any = "channel-0", receive_own_messages: bool = False,
                 rx_queue_size: int = 0, **kwargs: Any) -> None:
        super().__init__(channel, receive_own_messages, rx_queue_size, **kwargs)
        from can.interfaces import virtual

        with virtual.channels_lock:  # the queue on the channel: one that takes blocks
            first = self.queue
            self.channel.remove(first)
            self.queue = _BlockQueue(rx_queue_size)
            with first.mutex:  # a frame that came while this bus opened is kept
                for item in first.queue:
                    self.queue._put(item)
            self.channel.append(self.queue)
        self._unread: collections.deque[can.Message] = collections.deque()

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.send_block([msg], timeout)

    def _receivers(self) -> list[tuple[queue.Queue, bool]]:
        self._check_if_open()
        return [(q, q is not self.queue) for q in list(self.channel)
                if q is not self.queue or self.receive_own_messages]

    def send_block(self, msgs: Sequence[can.Message], timeout: float | None = None) -> None:
        """Send frames in order, as ``send`` one after the other would."""
        now = time.time()
        for bus_queue, rx in self._receivers():
            _put_all(bus_queue, [_copy_for(m, m.timestamp if self.preserve_timestamps else now,
                                           self.channel_id, rx) for m in msgs])

    def send_arrays(self, ids: np.ndarray, data: np.ndarray, stamps: np.ndarray) -> None:
        """Send standard-id classic frames: (n,) ids, (n, 8) data bytes and n time stamps
        (used when ``preserve_timestamps``). A BlockVirtualBus receiver gets its own
        FrameBlock, any other its own Messages."""
        if not len(ids):
            return
        times = np.asarray(stamps, np.float64) if self.preserve_timestamps \
            else np.full(len(ids), time.time())
        ids = np.asarray(ids, np.int64)
        for bus_queue, rx in self._receivers():
            block = FrameBlock(ids.copy(), np.array(data, np.uint8), times.copy(),
                               self.channel_id, rx)
            if isinstance(bus_queue, _BlockQueue) and bus_queue.maxsize <= 0:
                _put_all(bus_queue, [block])
            else:
                _put_all(bus_queue, block.messages())

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        self._check_if_open()
        if self._unread:
            return self._unread.popleft(), False
        try:
            item = self.queue.get(block=True, timeout=timeout)
        except queue.Empty:
            return None, False
        if isinstance(item, FrameBlock):
            msgs = item.messages()
            self._unread.extend(msgs[1:])
            return msgs[0], False
        return item, False

    def take(self, timeout_s: float, limit: int) -> list[FrameBlock | can.Message]:
        """Up to ``limit`` frames received, in order, as the blocks and Messages they came
        in (a block cut at the limit); waits up to ``timeout_s`` for the first, [] if none
        came."""
        self._check_if_open()
        out: list[FrameBlock | can.Message] = []
        count = 0
        while self._unread and count < limit:
            out.append(self._unread.popleft())
            count += 1
        q = self.queue
        with q.not_empty:
            if not out and not q._qsize():
                q.not_empty.wait_for(q._qsize, timeout_s)
            while count < limit and q._qsize():
                item = q._get()
                size = len(item) if isinstance(item, FrameBlock) else 1
                if count + size > limit:
                    assert isinstance(item, FrameBlock)
                    item, rest = item.split(limit - count)
                    q.queue.appendleft(rest)
                    q.frames += len(rest)
                    size = len(item)
                out.append(item)
                count += size
            q.not_full.notify_all()
        return out

    def wait_pending_at_most(self, frames: int, timeout_s: float) -> None:
        """Wait until at most ``frames`` are received and not yet read (a read takes
        them), or ``timeout_s`` has passed."""
        q = self.queue
        assert isinstance(q, _BlockQueue)
        with q.not_full:
            q.not_full.wait_for(lambda: q.frames + len(self._unread) <= frames, timeout_s)

    def pending(self) -> int:
        """Frames received and not yet read."""
        q = self.queue
        assert isinstance(q, _BlockQueue)
        with q.mutex:
            return q.frames + len(self._unread)


def _put_all(q: queue.Queue, items: list[Any]) -> None:
    """Append frames (Messages or FrameBlocks) to a receiver's queue in one step
    (python-can's queues are unbounded unless ``rx_queue_size`` is set; then they go in
    one at a time)."""
    if q.maxsize > 0:
        for m in items:
            q.put(m)
        return
    with q.mutex:
        for item in items:
            q._put(item)
        q.unfinished_tasks += len(items)
        q.not_empty.notify_all()


# the buses that move frames as blocks (take, send_arrays)
BLOCK_BUSES = (BlockVirtualBus, LinkBus)


def send_frames(bus: can.BusABC, ids: np.ndarray, data: np.ndarray,
                stamps: np.ndarray) -> None:
    """Send standard-id classic frames ((n,) ids, (n, 8) data, (n,) time stamps) in order:
    as one block where the bus takes one."""
    if isinstance(bus, BLOCK_BUSES):
        bus.send_arrays(ids, data, stamps)
        return
    for i, d, t in zip(ids.tolist(), map(bytes, data), np.asarray(stamps).tolist()):
        bus.send(can.Message(arbitration_id=i, data=d, is_extended_id=False, timestamp=t))

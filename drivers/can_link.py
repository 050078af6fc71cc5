"""A python-can bus between the bench and its simulated CAN devices in another process:
``can://link/<name>``, one end of a connected Unix ``SOCK_SEQPACKET`` socket pair made
before the device process forks (``make_link``; each process adopts its end under the
same name, ``adopt``).

Each datagram is a block of classic CAN frames in SocketCAN's ``struct can_frame``
layout (16 bytes: ``can_id`` little-endian u32 with the EFF/RTR/ERR flags in its top
bits, ``len``, three padding bytes, eight data bytes), followed by one float64 time stamp
per frame. So a simulated IMU's many frames cross as one datagram and arrays
(``send_arrays``, ``take``), and canopen's SDOs as single frames (``send``, ``recv``).
The socket gives flow control: a sender blocks while the reader is a socket buffer
behind, and no frame is lost. python-can's cross-process buses (``udp_multicast``,
``socketcand``) move one frame per datagram or text line, which costs more than the
simulation itself.
"""

from __future__ import annotations

import collections
import functools
import select
import socket
import struct
import time
from typing import Any

import can
import numpy as np

from drivers.can_frames import FrameBlock

# struct can_frame (linux/can.h), then the stamps after the frames of a datagram
CAN_FRAME = np.dtype([("can_id", "<u4"), ("len", "u1"), ("pad", "u1", (3,)),
                      ("data", "u1", (8,))])
_EFF, _RTR, _ERR = 0x80000000, 0x40000000, 0x20000000
_EFF_MASK, _SFF_MASK = 0x1FFFFFFF, 0x7FF
_ONE = struct.Struct("<IB3x8sd")  # a datagram of one frame: CAN_FRAME, then its stamp
FRAMES_PER_DATAGRAM = 2048  # 48 KiB: under a Unix socket's default send buffer
_RECV_BYTES = FRAMES_PER_DATAGRAM * (CAN_FRAME.itemsize + 8)
_SOCKET_BUFFER_BYTES = 4 << 20  # asked for; the kernel caps it at net.core.wmem_max

# this process's ends of the links, by name, until a bus opens them
_ENDS: dict[str, socket.socket] = {}


@functools.cache
def available() -> bool:
    """True where this system has Unix ``SOCK_SEQPACKET`` socket pairs (Linux does;
    elsewhere a simulation keeps its CAN devices in threads, on virtual buses)."""
    try:
        a, b = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    except (AttributeError, OSError):
        return False
    a.close()
    b.close()
    return True


def make_link() -> tuple[socket.socket, socket.socket]:
    """A connected pair of ends: one for this process, one for a child it forks."""
    a, b = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    for end in (a, b):
        for opt in (socket.SO_SNDBUF, socket.SO_RCVBUF):
            try:
                end.setsockopt(socket.SOL_SOCKET, opt, _SOCKET_BUFFER_BYTES)
            except OSError:
                pass
    return a, b


def adopt(name: str, end: socket.socket) -> None:
    """``end`` is what ``can://link/<name>`` opens in this process (once)."""
    _ENDS[name] = end


def pack(ids: np.ndarray, data: np.ndarray, stamps: np.ndarray) -> bytes:
    """One datagram of standard 8-byte frames: as ``struct can_frame``, then their
    stamps."""
    frames = np.zeros(len(ids), CAN_FRAME)
    frames["can_id"] = np.asarray(ids, np.int64).astype(np.uint32)
    frames["len"] = 8
    frames["data"] = data
    return frames.tobytes() + np.asarray(stamps, "<f8").tobytes()


def unpack(datagram: bytes) -> tuple[np.ndarray, np.ndarray]:
    """(frames as CAN_FRAME, stamps) of one datagram."""
    n = len(datagram) // (CAN_FRAME.itemsize + 8)
    split = n * CAN_FRAME.itemsize
    return (np.frombuffer(datagram, CAN_FRAME, n),
            np.frombuffer(datagram, "<f8", n, split))


def _message(frame: Any, stamp: float, channel: str) -> can.Message:
    return _frame_message(int(frame["can_id"]), int(frame["len"]), bytes(frame["data"]),
                          stamp, channel)


def _frame_message(raw: int, size: int, data: bytes, stamp: float,
                   channel: str) -> can.Message:
    extended = bool(raw & _EFF)
    return can.Message(timestamp=stamp, arbitration_id=raw & (_EFF_MASK if extended
                                                               else _SFF_MASK),
                       is_extended_id=extended, is_remote_frame=bool(raw & _RTR),
                       is_error_frame=bool(raw & _ERR), dlc=size,
                       data=None if raw & _RTR else data[:size], channel=channel,
                       is_rx=True)


class LinkClosed(can.CanOperationError):
    """The other end of a link is closed: its process ended, or closed its bus."""


class LinkBus(can.BusABC):
    """One end of a link (module docstring), as a python-can bus."""

    def __init__(self, channel: str, preserve_timestamps: bool = False,
                 **kwargs: Any) -> None:
        end = _ENDS.pop(channel, None)
        if end is None:
            raise can.CanInitializationError(
                f"no link named {channel!r} in this process (a link is made with the "
                "device process, and opened once)")
        super().__init__(channel, **kwargs)
        self.channel_info = f"link {channel}"
        self.channel = channel
        self._sock = end
        self._closed = False
        self.preserve_timestamps = preserve_timestamps
        self._items: collections.deque[FrameBlock | can.Message] = collections.deque()

    # -- sending -----------------------------------------------------------------------
    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if msg.is_fd or len(msg.data) > 8:
            raise can.CanOperationError(f"CAN link {self.channel}: classic frames of at "
                                        f"most 8 bytes, not {len(msg.data)} (FD)")
        raw = msg.arbitration_id | (_EFF if msg.is_extended_id else 0) \
            | (_RTR if msg.is_remote_frame else 0) | (_ERR if msg.is_error_frame else 0)
        stamp = msg.timestamp if self.preserve_timestamps else time.time()
        self._send(_ONE.pack(raw, msg.dlc, bytes(msg.data), stamp))  # CAN_FRAME + stamp

    def send_arrays(self, ids: np.ndarray, data: np.ndarray, stamps: np.ndarray) -> None:
        """Send standard-id classic 8-byte frames: (n,) ids, (n, 8) data, n stamps (sent
        when ``preserve_timestamps``), in datagrams of at most FRAMES_PER_DATAGRAM."""
        if not self.preserve_timestamps:
            stamps = np.full(len(ids), time.time())
        for i in range(0, len(ids), FRAMES_PER_DATAGRAM):
            j = i + FRAMES_PER_DATAGRAM
            self._send(pack(ids[i:j], data[i:j], stamps[i:j]))

    def _send(self, datagram: bytes) -> None:
        if self._closed:
            raise can.CanOperationError(f"CAN link {self.channel}: closed")
        try:
            self._sock.sendall(datagram)
        except OSError as exc:
            raise LinkClosed(f"CAN link {self.channel}: the other end is gone "
                             f"({exc.strerror or exc})") from None

    # -- receiving ---------------------------------------------------------------------
    def _fill(self, timeout_s: float | None, limit: int = 1) -> None:
        """Receive datagrams: wait up to ``timeout_s`` for the first, then take those
        already there until ``limit`` frames are held."""
        wait = timeout_s
        while self._held() < limit and not self._closed:
            try:
                ready, _, _ = select.select([self._sock], [], [], wait)
            except (OSError, ValueError):
                return
            if not ready:
                return
            try:
                datagram = self._sock.recv(_RECV_BYTES)
            except OSError:
                datagram = b""
            if not datagram:  # the other end closed: nothing more will come
                if wait:
                    time.sleep(wait)
                return
            if len(datagram) == _ONE.size:  # one frame (an SDO): no arrays
                raw, size, data, stamp = _ONE.unpack(datagram)
                self._items.append(_frame_message(raw, size, data, stamp, self.channel))
                wait = 0.0
                continue
            frames, stamps = unpack(datagram)
            plain = ((frames["can_id"] & (_EFF | _RTR | _ERR)) == 0) & (frames["len"] == 8)
            if plain.all():
                ids = (frames["can_id"] & _SFF_MASK).astype(np.int64)
                self._items.append(FrameBlock(ids, frames["data"].copy(), stamps.copy(),
                                              self.channel, True))
            else:
                self._items.extend(_message(f, float(t), self.channel)
                                   for f, t in zip(frames, stamps))
            wait = 0.0

    def _held(self) -> int:
        return sum(len(i) if isinstance(i, FrameBlock) else 1 for i in self._items)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if not self._items:
            self._fill(timeout)
        if not self._items:
            return None, False
        item = self._items.popleft()
        if isinstance(item, FrameBlock):
            msgs = item.messages()
            self._items.extendleft(reversed(msgs[1:]))
            return msgs[0], False
        return item, False

    def take(self, timeout_s: float, limit: int) -> list[FrameBlock | can.Message]:
        """Up to ``limit`` frames received, in order, as the blocks and Messages they came
        in (a block cut at the limit); waits up to ``timeout_s`` for the first."""
        self._fill(timeout_s if not self._items else 0.0, limit)
        out: list[FrameBlock | can.Message] = []
        count = 0
        while self._items and count < limit:
            item = self._items.popleft()
            size = len(item) if isinstance(item, FrameBlock) else 1
            if count + size > limit:
                assert isinstance(item, FrameBlock)
                item, rest = item.split(limit - count)
                self._items.appendleft(rest)
                size = len(item)
            out.append(item)
            count += size
        return out

    def shutdown(self) -> None:
        if not self._closed:
            self._closed = True
            try:
                self._sock.close()
            except OSError:
                pass
        super().shutdown()

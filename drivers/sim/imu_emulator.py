"""IMU emulators: a simulated ``World`` served as real wire bytes.

- kvh1750 / stim300 frames on a pty (``os.openpty``; the slave path is the port) or on
  loopback TCP; kvh1750 answers its ASCII configuration commands (wire-protocols.md).
- can-imu frames on a python-can bus (``can://virtual/<channel>`` in one process,
  ``can://udp_multicast/<group>`` across processes).

Pacing: ``speed`` times real time, or (``speed=None``) backpressure: on a pty the unread
bytes in the slave's input queue (FIONREAD on the slave fd) are kept under
``BACKLOG_BYTES``; on TCP blocking sends with a small SO_SNDBUF (in lockstep a large
one: the clock bounds the backlog, and a pty's 18 KB would make the host wait for
every refill in a simulation that runs hundreds of times real time). CAN has no flow control,
so CAN with ``speed=None`` runs at real time. In a simulated bench run a lockstep
``HostClock`` (drivers/sim/lockstep.py) also bounds the world: it is never stepped past
the clock's horizon (the emulator waits on the clock), so the stream starts at slot 0
and the world runs a fixed lead ahead of the host; on a pty the emulator makes its next
chunk while the reader drains the last (``AHEAD_BYTES``). CAN frames on a virtual bus then
carry their sample's simulated time as timestamp. Standalone serving has no clock.

Faults (``ImuFaults``, seeded, chunking-invariant: one uniform draw per byte and one per
frame from separate streams): byte corruption rate, frame drop rate, silence of
``silence_s`` from IMU time ``silence_at_s``. ``Injection`` records exactly what was
done, by sample slot, so tests can predict the decoder's counts.
"""

from __future__ import annotations

import fcntl
import os
import select
import socket
import struct
import termios
import time
import tty
from collections import deque

import numpy as np

from drivers.errors import UsageError
from drivers.imu import kvh1750, stim300
from drivers.sim.imu_faults import Faulter, ImuFaults, Injection
from drivers.sim.imu_server import ImuServer
from drivers.sim.loopback import listen, socket_url

__all__ = ["ImuFaults", "Injection", "SerialImuServer", "serve_imu"]

BACKLOG_BYTES = 4032  # just under the pty line discipline's 4095-byte queue: 112 kvh1750 frames
# lockstep over TCP: the clock bounds the backlog, so the socket may hold all it lets the
# world run ahead (a hold's 10 s is 72 KB at 200 Hz, 360 KB at 1000 Hz)
LOCKSTEP_SNDBUF = 1 << 20
# lockstep on a pty: stream bytes made ahead while the pty is full (the next chunk is
# computed while the reader drains the last), at most this many waiting to be written
AHEAD_BYTES = 1 << 16
SERIAL_FRAME = {"kvh1750": (36, 4), "stim300": (38, 1)}   # frame length, header length
PROTOCOLS = ("kvh1750", "stim300", "can-imu")


def _make_source(world, protocol: str, faults: ImuFaults):
    """(n -> (slots, (n, L) uint8 frames)) over the world's measured increments, as the
    IMU's axis wiring reports them."""
    rate = float(world.rate_hz)
    if protocol == "kvh1750":
        kvh = kvh1750.Encoder(rate)

        def source(n: int):
            s = world.step(n)
            return s.index, np.frombuffer(kvh.encode(*faults.remap(s.dtheta_rad, s.dv_mps)),
                                          np.uint8).reshape(n, 36)
        return source
    if protocol == "stim300":
        enc = stim300.Encoder()

        def source(n: int):
            s = world.step(n)
            return s.index, np.frombuffer(enc.encode(*faults.remap(s.dtheta_rad, s.dv_mps)),
                                          np.uint8).reshape(n, 38)
        return source
    raise UsageError(f"IMU protocol '{protocol}': expected one of {', '.join(PROTOCOLS)}")


class SerialImuServer(ImuServer):
    """Serves kvh1750 / stim300 bytes on a pty or a TCP socket from a thread."""

    def __init__(self, world, protocol: str = "kvh1750", *, pty: bool = True,
                 tcp: str | None = None, speed: float | None = None,
                 faults: ImuFaults | None = None, seconds: float | None = None,
                 host_clock=None) -> None:
        super().__init__(f"imu-{protocol}")
        if protocol not in SERIAL_FRAME:
            raise UsageError(f"serial IMU protocol '{protocol}': expected kvh1750 or stim300")
        if speed is not None and speed <= 0:
            raise UsageError(f"--speed {speed}: expected a positive factor")
        self.world, self.protocol, self.speed = world, protocol, speed
        self.rate_hz = float(world.rate_hz)
        self.frame_len, hdr = SERIAL_FRAME[protocol]
        self.faults = faults or ImuFaults()
        self._faulter = Faulter(self.faults, self.rate_hz, hdr, protocol)
        self._source = _make_source(world, protocol, self.faults)
        self.seconds = seconds
        self.host_clock = host_clock  # lockstep HostClock, or None (free running)
        self._config_mode = False
        self._cmd_buf = b""
        # lockstep on a pty: (bytes not yet written, world slot after them or -1 for a
        # reply, their length), oldest first; a chunk is noted to the clock once written
        self._ahead: deque[tuple[memoryview, int, int]] = deque()
        self._ahead_bytes = 0
        self._master: int | None = None  # pty: the emulator's end, and the reader's
        self._slave: int | None = None
        self._listener: socket.socket | None = None  # TCP
        self._conn: socket.socket | None = None
        if tcp is not None:
            self._listener = listen(tcp, "IMU TCP address")
            self.url = socket_url(*self._listener.getsockname()[:2])
        else:
            self._master, slave = os.openpty()
            os.set_blocking(self._master, False)  # a full pty: _send waits, and can stop
            tty.setraw(slave)
            self.url = os.ttyname(slave)
            os.close(slave)      # reopened once a reader has opened the port (_connected)

    def _warm(self) -> None:
        # the world and encoder kernels, so a reader never waits on a compile for its
        # first byte
        self._source(0)

    # -- transport ---------------------------------------------------------------------
    def _release(self) -> None:
        for name in ("_conn", "_listener"):
            s = getattr(self, name)
            if s is not None:
                try:
                    s.close()
                except OSError:
                    pass
                setattr(self, name, None)
        for name in ("_master", "_slave"):
            fd = getattr(self, name)
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
                setattr(self, name, None)

    def _unread(self) -> int:
        assert self._slave is not None  # a reader has the pty
        buf = fcntl.ioctl(self._slave, termios.FIONREAD, b"\0\0\0\0")
        return struct.unpack("i", buf)[0]

    def _connected(self) -> bool:
        """True once a reader has the port: the stream starts at the reader's open, so
        nothing is lost to the flush that pyserial does when it opens a port."""
        if self._master is not None:
            if self._slave is None:
                p = select.poll()
                p.register(self._master, select.POLLHUP)
                if p.poll(50):                    # POLLHUP: nobody has the slave open
                    time.sleep(0.02)              # (poll returns at once then: don't spin)
                    return False
                # let the reader finish its own setup (in lockstep nothing goes out
                # before the reader's first command)
                if self.host_clock is None:
                    time.sleep(0.1)
                self._slave = os.open(self.url, os.O_RDWR | os.O_NOCTTY)
            return True
        if self._conn is None and self._listener is not None:
            r, _, _ = select.select([self._listener], [], [], 0.05)
            if not r:
                return False
            self._conn, _ = self._listener.accept()
            lockstep = self.host_clock is not None and self.speed is None
            self._conn.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF,
                                  LOCKSTEP_SNDBUF if lockstep else 4096)
            self._conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            if self.host_clock is None:  # pyserial flushes its input right after connecting
                time.sleep(0.1)          # (lockstep: nothing goes out before a command)
        return True

    def _send(self, data: bytes) -> None:
        if self._ahead:  # behind the frames made ahead: the stream keeps its order
            self._queue(data, -1)
            return
        if self._master is not None:
            view = memoryview(data)
            while view and not self._stop.is_set():
                try:
                    n = os.write(self._master, view)
                    view = view[n:]
                except BlockingIOError:  # the pty is full: wake when the reader makes room
                    self._wait_writable()
        elif self._conn is not None:      # a reader that hung up gets nothing more
            try:
                self._conn.sendall(data)
            except OSError:
                self._conn.close()
                self._conn = None

    def _queue(self, data: bytes, end_slot: int) -> None:
        self._ahead.append((memoryview(data), end_slot, len(data)))
        self._ahead_bytes += len(data)

    def _write_ahead(self) -> bool:
        """Write what the pty takes of the bytes made ahead (never waits); each chunk
        written whole is noted to the clock. True once nothing is left."""
        assert self._master is not None and self.host_clock is not None
        while self._ahead:
            view, end_slot, total = self._ahead[0]
            while view:
                try:
                    n = os.write(self._master, view)
                except BlockingIOError:
                    self._ahead[0] = (view, end_slot, total)
                    return False
                view = view[n:]
                self._ahead_bytes -= n
            self._ahead.popleft()
            if end_slot >= 0:
                self.host_clock.note_produced(end_slot, total)
        return True

    def _wait_writable(self, timeout_ms: int = 5) -> None:
        assert self._master is not None  # the pty's path only
        room = select.poll()
        room.register(self._master, select.POLLOUT)
        room.poll(timeout_ms)

    def _poll_commands(self) -> None:
        fd = self._master if self._master is not None else self._conn
        if fd is None:
            return
        r, _, _ = select.select([fd], [], [], 0)
        if not r:
            return
        try:
            data = os.read(self._master, 4096) if self._master is not None \
                else self._conn.recv(4096) if self._conn is not None else b""
        except OSError:
            data = b""
        if not data and self._conn is not None:
            self._conn.close()
            self._conn = None
            return
        self._cmd_buf += data
        while b"\n" in self._cmd_buf:
            line, self._cmd_buf = self._cmd_buf.split(b"\n", 1)
            reply = self._answer(line.decode("ascii", "replace").strip())
            if reply is not None:
                self._send((reply + "\n").encode("ascii"))
            elif self.host_clock is not None:
                self.host_clock.note_unanswered("imu")

    def _answer(self, line: str) -> str | None:
        if self.protocol != "kvh1750" or not self.faults.answer_commands:
            return None
        if line == "=CONFIG,1":
            self._config_mode = True
            return "CONFIG,1"
        if line == "=CONFIG,0":
            self._config_mode = False
            self._restart_segment()
            return "CONFIG,0"
        if line == "?DR" or line.startswith("=DR,"):
            return f"DR,{self.rate_hz:g}"      # a running world keeps its rate
        if line == "?ROTFMT":
            return "ROTFMT,DELTA"
        return None

    # -- the streaming loop ------------------------------------------------------------
    def _restart_segment(self) -> None:
        self._faulter.log.stream_start_slot = int(self.world.sample_index)
        if self.host_clock is not None:
            self.host_clock.set_stream_start(self.world.sample_index)
            self.host_clock.set_silence(self._faulter.silent_slots())
        self._segment_sent = 0
        self._t_ref = time.monotonic()

    def _due(self) -> int:
        """Slots to produce now (0: wait a little)."""
        if self.speed is not None:
            due = int((time.monotonic() - self._t_ref) * self.rate_hz * self.speed)
            return min(due - self._segment_sent, 4096)
        if self.host_clock is not None:  # lockstep: the clock's lead bounds the backlog,
            return 4096                  # and a full pty holds the bytes made ahead
        if self._master is not None:
            return (BACKLOG_BYTES - self._unread()) // self.frame_len
        return 32

    def _run(self) -> None:
        while not self._stop.is_set() and not self._connected():
            pass
        self._restart_segment()
        limit = None if self.seconds is None else int(round(self.seconds * self.rate_hz))
        silence_done = False
        ahead = self.host_clock is not None and self._master is not None  # made ahead
        try:
            while not self._stop.is_set():
                if not self._connected():
                    continue
                self._poll_commands()
                written = not ahead or self._write_ahead()  # a reply queued behind too
                if self._config_mode:
                    if written:
                        time.sleep(0.002)
                    else:
                        self._wait_writable(2)
                    continue
                if limit is not None and self._segment_sent >= limit:
                    break
                if not written and self._ahead_bytes >= AHEAD_BYTES:
                    self._wait_writable()
                    continue
                n = self._due()
                if limit is not None:
                    n = min(n, limit - self._segment_sent)
                if n > 0 and ahead and self._ahead:
                    # bytes still wait for the pty: make more only if the clock allows
                    # it now (a wait here would keep them from the reader)
                    n = min(n, self.host_clock.room(self.world.sample_index))
                    if n <= 0:
                        self._wait_writable()
                        continue
                elif n > 0 and self.host_clock is not None:
                    n = min(n, self.host_clock.claim(self.world.sample_index))
                    if n <= 0:
                        continue          # waited on the host clock; poll the port again
                if n <= 0:
                    time.sleep(0.001)
                    continue
                slots, frames = self._source(n)
                self._segment_sent += n
                slots, frames, _ = self._faulter.bad_samples(slots, frames)
                silent = self._faulter.silent_mask(slots)
                out, _ = self._faulter.apply(slots, frames)
                if silent.any() and self.speed is None and not silence_done \
                        and self.host_clock is None:
                    silence_done = True
                    time.sleep(self.faults.silence_s)   # real silence on the wire
                if ahead:
                    self._queue(out.tobytes(), self.world.sample_index)
                    continue
                if len(out):
                    self._send(out.tobytes())
                    if self.speed is None and self._master is not None \
                            and self.host_clock is None:
                        # the pty moves written bytes to the reader's queue a moment
                        # later; wait for that before FIONREAD is asked again, or the
                        # backlog check misses them and the world runs seconds ahead
                        time.sleep(0.0003)
                if self.host_clock is not None:   # lockstep: silence is in IMU time
                    self.host_clock.note_produced(self.world.sample_index, out.size)
            while self._ahead and not self._stop.is_set() and not self._write_ahead():
                self._wait_writable()
            self._drain()
        finally:
            self.finished.set()
            self._release()

    def _drain(self, timeout_s: float = 5.0) -> None:
        """At the end of the served time, let the reader take what is queued. The pty
        pushes written bytes to the slave asynchronously, so the queue must read empty
        for 0.1 s in a row."""
        deadline = time.monotonic() + timeout_s
        empty_since = None
        while self._master is not None and time.monotonic() < deadline \
                and not self._stop.is_set():
            now = time.monotonic()
            if self._unread() > 0:
                empty_since = None
            elif empty_since is None:
                empty_since = now
            elif now - empty_since >= 0.1:
                break
            time.sleep(0.005)
        if self._conn is not None:
            try:
                self._conn.shutdown(socket.SHUT_WR)
            except OSError:
                pass


def serve_imu(world, protocol: str = "kvh1750", *, pty: bool = False, tcp: str | None = None,
              can_url: str | None = None, speed: float | None = None,
              faults: ImuFaults | None = None, seconds: float | None = None):
    """Start an IMU emulator; the returned server's ``url`` is the address to print."""
    if protocol == "can-imu":  # python-can only when CAN is served
        from drivers.sim.can_imu_emulator import CanImuServer

        return CanImuServer(world, can_url or "can://virtual/imu", speed=speed,
                            faults=faults, seconds=seconds).start()
    if can_url is not None:
        raise UsageError(f"IMU protocol '{protocol}' is serial: use --pty or --tcp, not --can")
    return SerialImuServer(world, protocol, pty=tcp is None, tcp=tcp, speed=speed,
                           faults=faults, seconds=seconds).start()

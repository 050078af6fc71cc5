"""Simulated ``scpi-table`` controller: answers the command language of
wire-protocols.md over loopback TCP (a thread per connection) or a pty, by commanding
the axes of the one simulated World, so the simulated IMU senses what the table does.

Demands beyond a limit are refused with ``ERR 4`` (never clipped), an open interlock or
a wrong mode gives ``ERR 3``, a latched fault ``ERR 5``. Fault knobs: TableFaults.

The host watchdog (``:watchdog <s>``, docs/table-protocols.md): once armed, no line from
the connection that armed it for that long (wall clock, as a real controller counts),
or that connection closing, stops the table by itself.
"""

from __future__ import annotations

import os
import select
import socket
import threading
import time
import tty

from drivers.errors import InterlockOpen, LimitExceeded, TableError, UsageError
from drivers.sim.loopback import listen, socket_url
from drivers.sim.table_common import TableFaults
from drivers.sim.table_world import WorldTable
from drivers.table.base import HOST_LOST_FAULT, check_watchdog_s

IDN = "rins-bench,SIM-SCPI-TABLE,0,1.0"
DEFAULT_TCP_PORT = 9888


class ScpiResponder:
    """Turns one command line into one reply line (or None: the table stays silent)."""

    def __init__(self, world, faults: TableFaults | None = None) -> None:
        self.table = WorldTable(world)
        self.faults = faults or TableFaults()
        self.table.arm(self.faults, takes_pins=True)  # WorldTable.line, each line
        self._lock = threading.RLock()
        self.watchdog_s = 0.0  # the host watchdog: 0 off
        self._watcher: object = None  # the connection that armed it
        self._heard_s = 0.0  # monotonic time of that connection's last line
        self._source: object = None  # the connection of the line being handled

    def tick(self) -> None:
        """Fire due timed faults without waiting for a command, and the host watchdog
        (WorldClock on_tick)."""
        with self._lock:
            self.table.apply_faults(self.faults)
            if self.watchdog_s and time.monotonic() - self._heard_s > self.watchdog_s:
                self.host_lost()

    def handle_line(self, text: str, source: object = None) -> str | None:
        """One line as it came from the connection ``source`` (an empty one gets no
        reply), at the slot the host pinned it at, if it did (WorldTable.line)."""
        with self._lock, self.table.line():
            if source is self._watcher:
                self._heard_s = time.monotonic()
            self._source = source
            return self.handle(text) if text else None

    def closed(self, source: object) -> None:
        """The connection ``source`` closed: the host is lost if it armed the watchdog."""
        with self._lock:
            if self.watchdog_s and source is self._watcher:
                self.host_lost()

    def host_lost(self) -> None:
        """The host fell silent: each powered axis decelerates to rest at its
        acceleration limit and latches HOST_LOST_FAULT; the watchdog is off again."""
        with self._lock:
            self.watchdog_s, self._watcher = 0.0, None
            for axis in (1, 2):
                st = self.table.status(axis)
                if st.interlock == "Closed" and not st.fault_code:
                    self.table.inject_fault(axis, HOST_LOST_FAULT, ramp=True)

    def _watchdog(self, arg_text: str) -> str:
        value = _float(arg_text.strip())
        try:
            check_watchdog_s(value)
        except UsageError as exc:
            raise _BadArg(str(exc)) from None
        self.watchdog_s, self._watcher = value, (self._source if value else None)
        self._heard_s = time.monotonic()
        return "OK"

    def handle(self, line: str) -> str | None:
        with self._lock:
            self.table.apply_faults(self.faults)
            if self.faults.count_and_check_silent(self.table.now_s()):
                self.table.note_unanswered()
                return None
            line = line.strip()
            head, _, arg_text = line.partition(" ")
            head = head.lower()
            if any(head == r.lower() for r in self.faults.refuse_commands):
                return f"ERR {self.faults.refuse_code} {head} refused by the table"
            try:
                return self._dispatch(head, arg_text)
            except LimitExceeded as exc:
                return f"ERR 4 {_one_line(exc)}"
            except InterlockOpen as exc:
                return f"ERR 3 {_one_line(exc)}"
            except TableError as exc:
                return f"ERR {exc.code or 5} {_one_line(exc)}"
            except _BadArg as exc:
                return f"ERR 2 {exc}"

    def _dispatch(self, head: str, arg_text: str) -> str:
        t = self.table
        if head == "*idn?":
            return IDN
        if head == ":estop":
            t.estop()
            return "OK"
        if head == ":watchdog":
            return self._watchdog(arg_text)
        if head == ":watchdog?":
            return f"{self.watchdog_s:g}"
        handler = _AXIS_COMMANDS.get(head)
        if handler is None:
            return f"ERR 1 unknown command '{head}'"
        nargs, fn = handler
        args = [a.strip() for a in arg_text.split(",")] if arg_text.strip() else []
        if len(args) != nargs + 1:
            raise _BadArg(f"{head} expects <axis>{',<value>' * nargs}, got '{arg_text}'")
        axis = _axis(args[0])
        values = [_float(v) for v in args[1:]]
        return fn(t, axis, *values)


class _BadArg(Exception):
    pass


def _one_line(exc: Exception) -> str:
    return str(exc).replace("\n", " ").strip() or type(exc).__name__


def _axis(text: str) -> int:
    if text not in ("1", "2"):
        raise _BadArg(f"axis must be 1 or 2, got '{text}'")
    return int(text)


def _float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise _BadArg(f"expected a number, got '{text}'") from None
    if value != value or value in (float("inf"), float("-inf")):
        raise _BadArg(f"expected a finite number, got '{text}'")
    return value


def _ok(fn):
    def wrapped(*args):
        fn(*args)
        return "OK"
    return wrapped


def _status_text(t: WorldTable, axis: int) -> str:
    st = t.status(axis)
    return f"Fault:{st.fault_code}" if st.state == "Fault" else st.state


_AXIS_COMMANDS = {
    ":interlock:close": (0, _ok(lambda t, a: t.interlock(a, True))),
    ":interlock:open": (0, _ok(lambda t, a: t.interlock(a, False))),
    ":interlock?": (0, lambda t, a: t.status(a).interlock),
    ":mode:position": (0, _ok(lambda t, a: t.set_mode(a, "Position"))),
    ":mode:rate": (0, _ok(lambda t, a: t.set_mode(a, "Rate"))),
    ":mode:off": (0, _ok(lambda t, a: t.set_mode(a, "Off"))),
    ":mode?": (0, lambda t, a: t.status(a).mode),
    ":demand:position": (1, _ok(lambda t, a, v: t.move_to(a, v))),
    ":demand:delta": (1, _ok(lambda t, a, v: t.move_by(a, v))),
    ":demand:rate": (1, _ok(lambda t, a, v: t.set_rate(a, v))),
    ":limit:rate": (1, _ok(lambda t, a, v: t.set_limits(a, rate_deg_s=v))),
    ":limit:acc": (1, _ok(lambda t, a, v: t.set_limits(a, accel_deg_s2=v))),
    ":limit?": (0, lambda t, a: "{:.6f},{:.6f}".format(*t.limits(a))),
    ":read:position?": (0, lambda t, a: f"{t.status(a).position_deg:.6f}"),
    ":read:rate?": (0, lambda t, a: f"{t.status(a).rate_deg_s:.6f}"),
    ":read:status?": (0, _status_text),
    ":stop": (0, _ok(lambda t, a: t.stop(a))),
    ":fault:reset": (0, _ok(lambda t, a: t.reset_fault(a))),
}


def _serve_lines(responder: ScpiResponder, recv, send, stop: threading.Event,
                 source: object = None) -> None:
    """Read command lines with ``recv()`` (bytes, b'' at end) and ``send`` replies; the
    lines come from the connection ``source``."""
    buf = bytearray()
    while not stop.is_set():
        chunk = recv()
        if chunk is None:
            continue
        if not chunk:
            return
        buf += chunk
        replies = []
        while b"\n" in buf:
            raw, _, rest = bytes(buf).partition(b"\n")
            buf[:] = rest
            reply = responder.handle_line(raw.decode("ascii", errors="replace").strip(),
                                          source)
            if reply is not None:
                replies.append(reply.encode("ascii", errors="replace") + b"\n")
        if replies:  # the replies to one packet's lines in one send, as they were asked
            send(b"".join(replies))
        if len(buf) > 4096:
            buf.clear()


class ScpiTableServer:
    """The emulator on loopback TCP; ``url`` is what ScpiTable opens."""

    def __init__(self, world, address: str = ":0", faults: TableFaults | None = None
                 ) -> None:
        """``address``: "HOST:PORT" on loopback (drivers/sim/loopback.py; port 0: any)."""
        self.responder = ScpiResponder(world, faults)
        self._sock = listen(address, "table TCP address")
        self._sock.settimeout(0.1)
        self.host, self.port = self._sock.getsockname()[:2]
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._conns: list[socket.socket] = []

    @property
    def url(self) -> str:
        return socket_url(self.host, self.port)

    def tick(self) -> None:
        """Fire due timed faults (WorldClock on_tick)."""
        self.responder.tick()

    def start(self) -> ScpiTableServer:
        t = threading.Thread(target=self._accept_loop, name="scpi-table-accept", daemon=True)
        t.start()
        self._threads.append(t)
        return self

    def _accept_loop(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self._sock.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            conn.settimeout(0.1)
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._conns.append(conn)
            t = threading.Thread(target=self._serve, args=(conn,), daemon=True,
                                 name="scpi-table-conn")
            t.start()
            self._threads.append(t)

    def _serve(self, conn: socket.socket) -> None:
        def recv():
            try:
                return conn.recv(4096)
            except TimeoutError:
                return None
            except OSError:
                return b""

        try:
            _serve_lines(self.responder, recv, conn.sendall, self._stop, conn)
        except OSError:
            pass
        finally:
            conn.close()
            if not self._stop.is_set():  # the host went away, not the server
                self.responder.closed(conn)

    def close(self) -> None:
        """Stop serving: shut down the sockets first, so a thread waiting in ``accept``
        or ``recv`` wakes now, not at its next 0.1 s timeout."""
        self._stop.set()
        for sock in (self._sock, *self._conns):
            try:
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass  # not connected, or gone already
            try:
                sock.close()
            except OSError:
                pass
        for t in self._threads:
            t.join(timeout=1.0)

    def __enter__(self) -> ScpiTableServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()


class ScpiPtyServer:
    """The emulator on a pseudo-terminal; ``url`` is the slave device path."""

    def __init__(self, world, faults: TableFaults | None = None) -> None:
        self.responder = ScpiResponder(world, faults)
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.url = os.ttyname(self._slave)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def tick(self) -> None:
        """Fire due timed faults (WorldClock on_tick)."""
        self.responder.tick()

    def start(self) -> ScpiPtyServer:
        self._thread = threading.Thread(target=self._serve, name="scpi-table-pty", daemon=True)
        self._thread.start()
        return self

    def _serve(self) -> None:
        def recv():
            ready, _, _ = select.select([self._master], [], [], 0.1)
            if not ready:
                return None
            try:
                return os.read(self._master, 4096)
            except OSError:  # the other side closed: wait for the next opener
                self._stop.wait(0.05)
                return None

        def send(data: bytes) -> None:
            os.write(self._master, data)

        _serve_lines(self.responder, recv, send, self._stop)

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass

    def __enter__(self) -> ScpiPtyServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()


def serve_scpi(world, *, tcp: str | None = None, pty: bool = False,
               faults: TableFaults | None = None) -> ScpiTableServer | ScpiPtyServer:
    """Start a scpi-table emulator on ``tcp="host:port"`` (default 127.0.0.1:9888) or on
    a new pty (``pty=True``); the started server's ``url`` is the address to print."""
    if pty:
        return ScpiPtyServer(world, faults).start()
    return ScpiTableServer(world, tcp or f":{DEFAULT_TCP_PORT}", faults=faults).start()

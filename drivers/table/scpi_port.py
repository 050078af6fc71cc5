"""The byte side of the ``scpi-table`` driver (drivers/table/scpi.py): a pyserial port (a
serial device, a pty or ``socket://host:port``), read straight from its descriptor
(drivers/fdio.py) one reply line at a time, with every failure a one-line error naming
the port and the command."""

from __future__ import annotations

import socket
from collections.abc import Callable

import serial

from drivers.errors import DeviceError, DeviceNotFound, DeviceTimeout, ProtocolError, UsageError
from drivers.fdio import close_port, drain, port_fd, read_waiting, tcp_socket, write_all
from drivers.port_url import check_port_url
from drivers.replies import ReplyWait

MAX_REPLY_BYTES = 4096  # a reply line longer than this is not a scpi-table reply
QUICKACK = getattr(socket, "TCP_QUICKACK", None)  # Linux


class LinePort:
    """The port at ``port_url``; ``open`` raises UsageError for a malformed URL and
    DeviceNotFound for one that cannot be opened; a write blocked ``write_timeout_s``
    is a timeout."""

    def __init__(self, port_url: str, baudrate: int, timeout_s: float,
                 write_timeout_s: float) -> None:
        self.port_url, self.baudrate = port_url, baudrate
        self.timeout_s, self.write_timeout_s = timeout_s, write_timeout_s
        self.ser: serial.SerialBase | None = None
        self.fd: int | None = None  # the port's descriptor, read directly (fdio.py)
        self.sock: socket.socket | None = None  # the TCP socket under socket:// ports
        self.rx = bytearray()  # bytes read, not yet a whole line

    @property
    def is_open(self) -> bool:
        return self.ser is not None

    def open(self) -> None:
        check_port_url(self.port_url, "table port")
        try:
            self.ser = serial.serial_for_url(self.port_url, baudrate=self.baudrate,
                                             timeout=self.timeout_s,
                                             write_timeout=self.write_timeout_s)
        except ValueError as exc:
            raise UsageError(f"table port '{self.port_url}': not a valid port URL "
                             f"(expected a device path or socket://host:port): {exc}") from None
        except (serial.SerialException, OSError) as exc:
            reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise DeviceNotFound(f"table port '{self.port_url}' cannot be opened: "
                                 f"{reason}") from None
        self.fd = port_fd(self.ser)
        self.sock = tcp_socket(self.ser)
        if self.sock is not None:
            self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.rx.clear()

    def close(self) -> None:
        if self.ser is not None:
            try:
                close_port(self.ser)
            finally:
                self.ser, self.fd = None, None

    def read_line(self, command: str, wait: ReplyWait,
                  log: Callable[[str, str], None]) -> str:
        """One reply line to ``command`` before ``wait`` expires (chunked reads, never
        per byte); a timeout or a dropped connection is logged with ``log`` first."""
        while b"\n" not in self.rx:
            try:
                chunk = self._read_some(wait.slice_s())
            except (serial.SerialException, OSError) as exc:
                log(command, "DISCONNECTED")
                raise DeviceError(f"table on '{self.port_url}' dropped the connection "
                                  f"during '{command}': {exc}") from None
            if not chunk and wait.expired():  # asked only when nothing came
                log(command, "TIMEOUT")
                raise DeviceTimeout(f"table on '{self.port_url}' did not reply to "
                                    f"'{command}' within {wait.limit_s:g} s")
            self.rx += chunk
            if len(self.rx) > MAX_REPLY_BYTES:
                self.rx.clear()
                raise ProtocolError(f"table on '{self.port_url}' sent more than "
                                    f"{MAX_REPLY_BYTES} bytes without a line end after "
                                    f"'{command}' (wrong baud rate or not a scpi-table?)")
        line, _, rest = bytes(self.rx).partition(b"\n")
        self.rx[:] = rest
        try:
            return line.decode("ascii").strip()
        except UnicodeDecodeError:
            raise ProtocolError(f"table on '{self.port_url}' answered '{command}' with "
                                f"non-ASCII bytes {line[:16]!r} (wrong baud rate?)") from None

    def _read_some(self, wait_s: float) -> bytes:
        """What has arrived, waiting at most ``wait_s`` for the first byte."""
        assert self.ser is not None
        if self.fd is None:
            self.ser.timeout = wait_s
            return self.ser.read(self.ser.in_waiting or 1)
        data = read_waiting(self.fd, wait_s)
        self._quick_ack()
        return data

    def _quick_ack(self) -> None:
        """Over TCP, acknowledge each reply at once: a controller that sends the replies
        of an exchange one by one (with Nagle's algorithm on) holds back the next reply
        until the last is acknowledged, and a delayed acknowledgement costs 40 ms."""
        if self.sock is not None and QUICKACK is not None:
            try:
                self.sock.setsockopt(socket.IPPROTO_TCP, QUICKACK, 1)
            except OSError:
                pass

    def discard_input(self) -> None:
        """Drop what is queued (a late reply to a timed-out command)."""
        assert self.ser is not None
        self.rx.clear()
        if self.fd is None:
            self.ser.reset_input_buffer()
        else:
            while drain(self.fd):
                pass

    def write(self, data: bytes) -> None:
        assert self.ser is not None
        if self.fd is None:
            self.ser.write(data)
        else:
            write_all(self.fd, data, self.ser.write_timeout)
            self._quick_ack()

"""Reads straight from a port's non-blocking descriptor (a tty, a pty or a TCP socket
that pyserial opened): what is queued, in as few system calls as the kernel allows,
and writes to it without pyserial's select after every write.
pyserial's ``read`` costs a ``select`` and a timeout check per call, and a pty hands
over about 4 KB a call, so a fast stream pays for every 4 KB twice over."""

from __future__ import annotations

import os
import select
import socket
import time

import serial


def drain(fd: int, max_bytes: int = 65536) -> bytes:
    """Everything queued on ``fd`` now, up to ``max_bytes``; b"" if nothing is. An error
    after some bytes returns those bytes (the next call raises ``SerialException``)."""
    parts: list[bytes] = []
    total = 0
    while total < max_bytes:
        try:
            chunk = os.read(fd, max_bytes - total)
        except (BlockingIOError, InterruptedError):
            break
        except OSError as exc:
            if parts:
                break
            raise serial.SerialException(f"read failed: {exc}") from None
        if not chunk:  # a tty in raw mode (VMIN 0) reads nothing rather than EAGAIN
            break
        parts.append(chunk)
        total += len(chunk)
    return b"".join(parts)


def read_waiting(fd: int, wait_s: float, max_bytes: int = 65536) -> bytes:
    """What is queued on ``fd``, else what arrives within ``wait_s`` (b"" if nothing):
    one ``select`` only when nothing is queued. Readable with nothing to read is a
    closed port (``SerialException``)."""
    data = drain(fd, max_bytes)
    if data or wait_s <= 0:
        return data
    ready, _, _ = select.select([fd], [], [], wait_s)
    if not ready:
        return b""
    data = drain(fd, max_bytes)
    if not data:
        raise serial.SerialException("the port reports data to read but gives none "
                                     "(device disconnected?)")
    return data


def tcp_socket(port: object) -> socket.socket | None:
    """The TCP socket under a pyserial ``socket://`` port, else None (an ``rfc2217://``
    port has a socket too, but its stream carries telnet negotiation: pyserial's reads
    take that out)."""
    from serial.urlhandler.protocol_socket import Serial as SocketSerial

    if not isinstance(port, SocketSerial):
        return None
    sock = getattr(port, "_socket", None)
    return sock if isinstance(sock, socket.socket) else None


def port_fd(port: object) -> int | None:
    """The descriptor of a pyserial port that has one (posix serial, socket://), else
    None (loop://, rfc2217:// and the like keep pyserial's own reads)."""
    fd = getattr(port, "fd", None)  # serialposix
    if isinstance(fd, int):
        return fd
    sock = tcp_socket(port)
    if sock is None:
        return None
    try:
        return int(sock.fileno())
    except OSError:
        return None


def write_all(fd: int, data: bytes, timeout_s: float | None) -> None:
    """Write every byte of ``data`` to the non-blocking ``fd``, waiting for room at most
    ``timeout_s`` in all (None: for ever); ``SerialTimeoutException`` past it."""
    view = memoryview(data)
    deadline = None if timeout_s is None else time.monotonic() + timeout_s
    while view:
        try:
            view = view[os.write(fd, view):]
            continue
        except (BlockingIOError, InterruptedError):
            pass
        left = None if deadline is None else deadline - time.monotonic()
        if left is not None and left <= 0:
            raise serial.SerialTimeoutException("Write timeout")
        select.select([], [fd], [], left)


def close_port(port: serial.SerialBase) -> None:
    """Close a pyserial port; a ``socket://`` one without pyserial's 0.3 s sleep after
    the close (there for a device server that needs time before a quick reconnect: a
    bench closes its ports once, at the end of a run)."""
    sock = tcp_socket(port)
    if sock is None:
        port.close()
        return
    try:
        sock.shutdown(socket.SHUT_RDWR)
    except OSError:
        pass  # the peer has gone already
    sock.close()
    port._socket = None  # pyserial's own close, less its sleep
    port.is_open = False

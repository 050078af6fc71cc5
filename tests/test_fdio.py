"""drivers/fdio.py on a real pty: a drain takes every queued byte, in order, up to its
limit; a pty that hangs up ends the stream after the bytes already read."""

from __future__ import annotations

import os
import pty
import socket
import time
import tty

import pytest
import serial
import serial.rfc2217

from drivers.fdio import close_port, drain, port_fd, read_waiting, tcp_socket, write_all


def _raw_pty() -> tuple[int, int]:
    master, slave = pty.openpty()
    tty.setraw(slave)
    os.set_blocking(slave, False)
    return master, slave


def test_a_drain_takes_the_whole_queue_in_order_and_nothing_when_empty() -> None:
    master, slave = _raw_pty()
    try:
        assert drain(slave) == b""
        sent = bytes(range(256)) * 12  # 3 KB: inside one pty queue
        os.write(master, sent)
        got = b""
        for _ in range(100):  # the pty moves the bytes to the reader asynchronously
            got += drain(slave)
            if len(got) == len(sent):
                break
        assert got == sent
        assert drain(slave) == b""
    finally:
        os.close(master)
        os.close(slave)


def test_a_hang_up_ends_the_stream_after_the_bytes_already_read() -> None:
    master, slave = _raw_pty()
    try:
        os.write(master, b"last words")
        got = b""
        deadline = time.monotonic() + 5.0
        while len(got) < 10 and time.monotonic() < deadline:
            got += read_waiting(slave, 0.02)
        assert got == b"last words"
        os.close(master)  # a hang-up: the pty reads end of file or EIO from now on
        with pytest.raises(serial.SerialException):
            read_waiting(slave, 0.02)
    finally:
        os.close(slave)


def test_a_drain_stops_at_its_limit() -> None:
    master, slave = _raw_pty()
    try:
        os.write(master, b"x" * 1000)
        assert drain(slave, max_bytes=100) == b"x" * 100
    finally:
        os.close(master)
        os.close(slave)


def test_port_fd_of_a_posix_port_and_of_a_port_without_one() -> None:
    master, slave = pty.openpty()
    try:
        port = serial.Serial(os.ttyname(slave), timeout=0)
        try:
            assert port_fd(port) == port.fd
        finally:
            port.close()
        loop = serial.serial_for_url("loop://", timeout=0)
        assert port_fd(loop) is None
    finally:
        os.close(master)
        os.close(slave)



def test_a_socket_port_is_read_from_its_socket_and_an_rfc2217_port_is_not() -> None:
    """socket:// carries the device's bytes as they are; rfc2217:// carries telnet
    negotiation among them, which only pyserial's own reads take out."""
    listener = socket.create_server(("127.0.0.1", 0))
    try:
        port = serial.serial_for_url(f"socket://127.0.0.1:{listener.getsockname()[1]}",
                                     timeout=0)
        try:
            sock = tcp_socket(port)
            assert sock is not None and port_fd(port) == sock.fileno()
        finally:
            port.close()
    finally:
        listener.close()
    telnet = serial.rfc2217.Serial()  # not opened: give it the socket an open one has
    telnet._socket = socket.socket()
    try:
        assert tcp_socket(telnet) is None and port_fd(telnet) is None
    finally:
        telnet._socket.close()

def test_write_all_writes_every_byte_and_times_out_on_a_full_port() -> None:
    master, slave = _raw_pty()
    os.set_blocking(master, False)
    try:
        data = bytes(range(256)) * 8
        write_all(master, data, 1.0)  # 2 KB: room for all of it
        got = b""
        for _ in range(100):
            got += drain(slave)
            if len(got) == len(data):
                break
            time.sleep(0.01)
        assert got == data
        t0 = time.monotonic()
        with pytest.raises(serial.SerialTimeoutException):
            write_all(master, b"x" * 200_000, 0.3)  # nobody reads: the pty fills
        assert 0.25 <= time.monotonic() - t0 < 2.0
    finally:
        os.close(master)
        os.close(slave)


def test_a_socket_port_closes_at_once_and_its_peer_sees_the_end() -> None:
    """pyserial's own close of a socket:// port sleeps 0.3 s; close_port does not, and
    the peer still reads the bytes sent before the close, then end of stream."""
    with socket.create_server(("127.0.0.1", 0)) as server:
        host, tcp_port = server.getsockname()[:2]
        port = serial.serial_for_url(f"socket://{host}:{tcp_port}", timeout=0.1)
        peer, _ = server.accept()
        with peer:
            port.write(b"last words\n")
            t0 = time.monotonic()
            close_port(port)
            elapsed_s = time.monotonic() - t0
            assert not port.is_open
            peer.settimeout(1.0)
            got = b""
            while chunk := peer.recv(64):
                got += chunk
            assert got == b"last words\n"
    assert elapsed_s < 0.1, elapsed_s
    loop = serial.serial_for_url("loop://", timeout=0.1)  # not a socket: pyserial closes it
    close_port(loop)
    assert not loop.is_open

"""The scpi-table driver's pipelined exchange against bare loopback TCP peers: the lines
of one reading go out in one packet, the replies are read in order, a refusal in the
middle leaves no reply behind, and a peer that replies line by line (Nagle's algorithm
on) never makes an exchange wait out a delayed acknowledgement."""

from __future__ import annotations

import socket
import threading
import time

import pytest

from drivers.errors import TableError
from drivers.table.base import Axis
from drivers.table.scpi import ScpiTable


def _peer(listener, replies: list[bytes], got: list[bytes]) -> None:
    """A bare socket peer: records each recv() and answers each line with the next reply."""
    conn, _ = listener.accept()
    with conn:
        lines = 0
        while lines < len(replies):
            chunk = conn.recv(1000)
            if not chunk:
                return
            got.append(chunk)
            n = chunk.count(b"\n")
            conn.sendall(b"".join(replies[lines:lines + n]))
            lines += n


def test_status_is_one_exchange_of_five_lines_in_order():
    """status() sends its five queries in one write and reads the replies in order."""
    listener = socket.create_server(("127.0.0.1", 0))
    port = listener.getsockname()[1]
    got: list[bytes] = []
    replies = [b"12.500000\n", b"-0.250000\n", b"Moving\n", b"Closed\n", b"Position\n"]
    thread = threading.Thread(target=_peer, args=(listener, replies, got), daemon=True)
    thread.start()
    log: list[tuple[str, str]] = []
    with ScpiTable(f"socket://127.0.0.1:{port}",
                   command_log=lambda c, r: log.append((c, r))) as table:
        st = table.status(Axis.OUTER)
    thread.join(2)
    listener.close()
    assert got == [b":read:position? 2\n:read:rate? 2\n:read:status? 2\n:interlock? 2\n"
                   b":mode? 2\n"]  # one packet: one write
    assert (st.position_deg, st.rate_deg_s, st.state, st.interlock, st.mode) == \
        (12.5, -0.25, "Moving", "Closed", "Position")
    assert [c for c, _ in log] == [":read:position? 2", ":read:rate? 2", ":read:status? 2",
                                   ":interlock? 2", ":mode? 2"]


def test_an_err_inside_an_exchange_raises_after_every_reply_is_read():
    """A refusal in the middle: every reply is read and logged (none is left to be
    taken for the next command's), then the refusal raises with its own command."""
    listener = socket.create_server(("127.0.0.1", 0))
    port = listener.getsockname()[1]
    got: list[bytes] = []
    replies = [b"1.000000\n", b"ERR 2 bad argument\n", b"InPosition\n", b"OK\n"]
    thread = threading.Thread(target=_peer, args=(listener, replies, got), daemon=True)
    thread.start()
    log: list[tuple[str, str]] = []
    with ScpiTable(f"socket://127.0.0.1:{port}",
                   command_log=lambda c, r: log.append((c, r))) as table:
        with pytest.raises(TableError, match="refused ':read:rate\\? 1': ERR 2"):
            table.exchange([":read:position? 1", ":read:rate? 1", ":read:status? 1"])
        table.stop(Axis.INNER)  # the next command gets its own reply
    thread.join(2)
    listener.close()
    assert log == [(":read:position? 1", "1.000000"), (":read:rate? 1", "ERR 2 bad argument"),
                   (":read:status? 1", "InPosition"), (":stop 1", "OK")]


def test_an_exchange_does_not_wait_on_a_controller_that_replies_line_by_line():
    """A controller that sends each reply on its own (Nagle's algorithm on) holds the
    second reply of an exchange until the first is acknowledged; the driver acknowledges
    at once, so an exchange never waits out a delayed acknowledgement (40 ms on Linux)."""
    listener = socket.create_server(("127.0.0.1", 0))
    port = listener.getsockname()[1]

    def controller():
        conn, _ = listener.accept()
        buf = b""
        with conn:
            while True:
                data = conn.recv(4096)
                if not data:
                    return
                buf += data
                while b"\n" in buf:
                    _line, buf = buf.split(b"\n", 1)
                    conn.sendall(b"1.000000\n")
    thread = threading.Thread(target=controller, daemon=True)
    thread.start()
    took = []
    with ScpiTable(f"socket://127.0.0.1:{port}") as table:
        for _ in range(15):
            t0 = time.perf_counter()
            assert table.position_rate(Axis.INNER) == (1.0, 1.0)
            took.append(time.perf_counter() - t0)
    listener.close()
    assert sorted(took)[len(took) // 2] < 0.02  # a delayed acknowledgement: >= 0.04 s

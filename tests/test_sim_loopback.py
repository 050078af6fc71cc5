"""A simulated device serves this machine's loopback only, and every mistake in its
address or its report file is one line with exit 2 before anything is served
(drivers/sim/loopback.py, bench sim serve)."""

from __future__ import annotations

import socket
import sys

import _forked
import pytest
from _cli import one_line_error

from drivers.errors import UsageError
from drivers.sim.loopback import listen, socket_url

BENCH = [sys.executable, "-m", "bench", "sim", "serve"]


def _ipv6_loopback() -> tuple[str, ...]:
    """The IPv6 loopback spellings, where this machine has IPv6 loopback."""
    try:
        socket.create_server(("::1", 0), family=socket.AF_INET6).close()
    except OSError:
        return ()
    return ("[::1]:0", "::1:0")


_IPV6 = _ipv6_loopback()


@pytest.mark.parametrize("address, words", [
    ("8.8.8.8:0", ["not a loopback address", "127.0.0.1"]),
    ("0.0.0.0:0", ["not a loopback address"]),
    ("nosuchhost.invalid:0", ["does not resolve"]),
    ("garbage", ["expected HOST:PORT", "0 to 65535"]),
    ("127.0.0.1:99999", ["0 to 65535"]),
])
def test_an_address_off_this_machine_or_malformed_is_refused(address, words):
    with pytest.raises(UsageError) as caught:
        listen(address, "IMU TCP address")
    assert all(w in str(caught.value) for w in words) and "IMU TCP address" in str(caught.value)


def test_loopback_addresses_listen_and_a_port_in_use_is_named():
    for address in ("127.0.0.1:0", "localhost:0", ":0", None, *_IPV6):
        with listen(address, "table TCP address") as sock:
            assert sock.getsockname()[0] in ("127.0.0.1", "::1")
    assert socket_url("::1", 9888) == "socket://[::1]:9888"
    assert socket_url("127.0.0.1", 9888) == "socket://127.0.0.1:9888"
    with listen(":0", "table TCP address") as taken:
        port = taken.getsockname()[1]
        with pytest.raises(UsageError, match=f"'127.0.0.1:{port}' cannot be served"):
            listen(f"127.0.0.1:{port}", "table TCP address")


@pytest.mark.parametrize("args, words", [
    (["imu", "--tcp", "8.8.8.8:0"], ["IMU TCP address '8.8.8.8:0'", "loopback"]),
    (["table", "--tcp", "0.0.0.0:9888"], ["table TCP address '0.0.0.0:9888'", "loopback"]),
    (["imu", "--pty", "--table", "tcp:nosuchhost.invalid:0"], ["does not resolve"]),
    (["imu", "--pty", "--report", "/nonexistent-dir/r.json"],
     ["--report /nonexistent-dir/r.json", "does not exist"]),
    (["imu", "--pty", "--report", "/tmp"], ["--report /tmp", "is a directory"]),
    (["table", "--can", "foo"], ["--can 'foo'", "expected can://iface/channel"]),
    (["imu", "--pty", "--speed", "1e-9"], ["--speed 1e-09", "at least 0.01"]),
    (["table", "--speed", "0.001"], ["--speed 0.001", "at least 0.01"]),
])
def test_bench_sim_serve_refuses_before_serving(args, words):
    one_line_error(_forked.run(BENCH + args, capture_output=True, text=True, timeout=60),
                   *words)

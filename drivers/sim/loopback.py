"""The listening socket of a simulated device served on TCP: on this machine's loopback
only (the simulated devices are for this machine's bench, cli.md), from a ``HOST:PORT``
text whose every mistake is a one-line usage error (exit 2), not a traceback."""

from __future__ import annotations

import ipaddress
import socket

from drivers.errors import UsageError

LOOPBACK = "127.0.0.1"


def listen(address: str | None, what: str, default_port: int = 0) -> socket.socket:
    """A socket listening on ``address`` ("HOST:PORT", "HOST:" or ":PORT"; port 0: any
    free one; None: 127.0.0.1 and ``default_port``). UsageError naming ``what`` (e.g.
    "IMU TCP address") for a malformed address, a host that is not this machine's
    loopback or does not resolve, or one that cannot be served (a port in use)."""
    host, port = LOOPBACK, default_port
    if address is not None:
        h, colon, p = address.rpartition(":")
        if not colon or not p.isdigit() or int(p) > 65535:
            raise UsageError(f"{what} '{address}': expected HOST:PORT with a port of "
                             "0 to 65535 (0: any free port)")
        host, port = (h.strip("[]") or LOOPBACK), int(p)
    try:
        resolved = {str(info[4][0]) for info in socket.getaddrinfo(
            host, port, type=socket.SOCK_STREAM)}
    except socket.gaierror as exc:
        raise UsageError(f"{what} '{host}:{port}': the host does not resolve "
                         f"({exc.strerror}); expected a loopback host such as "
                         f"{LOOPBACK}") from None
    if not all(ipaddress.ip_address(a.split("%")[0]).is_loopback for a in resolved):
        raise UsageError(f"{what} '{host}:{port}': not a loopback address; expected "
                         f"{LOOPBACK}, ::1 or localhost (a simulated device serves this "
                         "machine only)")
    try:
        return socket.create_server((host, port))
    except OSError as exc:
        raise UsageError(f"{what} '{host}:{port}' cannot be served: "
                         f"{exc.strerror or exc}") from None

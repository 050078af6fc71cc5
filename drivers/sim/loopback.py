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
    shown = f"[{host}]:{port}" if ":" in host else f"{host}:{port}"
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as exc:
        raise UsageError(f"{what} '{shown}': the host does not resolve "
                         f"({exc.strerror}); expected a loopback host such as "
                         f"{LOOPBACK}") from None
    if not all(ipaddress.ip_address(str(i[4][0]).split("%")[0]).is_loopback for i in infos):
        raise UsageError(f"{what} '{shown}': not a loopback address; expected "
                         f"{LOOPBACK}, ::1 or localhost (a simulated device serves this "
                         "machine only)")
    try:  # the family the host resolves to first (::1 is IPv6)
        return socket.create_server((host, port), family=infos[0][0])
    except OSError as exc:
        raise UsageError(f"{what} '{shown}' cannot be served: "
                         f"{exc.strerror or exc}") from None


def socket_url(host: str, port: int) -> str:
    """The pyserial URL of a device listening on ``host``, ``port``: socket://HOST:PORT
    (an IPv6 host in brackets)."""
    return f"socket://[{host}]:{port}" if ":" in host else f"socket://{host}:{port}"

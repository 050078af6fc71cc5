"""The one way the drivers (and the simulated CAN devices) open a CAN bus: a
``can://<interface>/<channel>`` URL on any python-can interface (``can://socketcan/can0``,
``can://virtual/bench``, across processes ``can://udp_multicast/239.74.163.2``).

``udp_multicast`` (docs/protocols.md) carries CAN frames as UDP datagrams to a multicast
group, so two processes on one host share a bus without a vcan module. It stays on the
host: python-can's own socket binds every address and joins its group on whatever
interface the default route names (the LAN), so we open the group ourselves: bound to
the group address (nothing but that group's datagrams is received), joined on the
loopback interface only, sent out of it with a TTL of 0 (a datagram never leaves the
host), hearing its own group only (Linux ``IP_MULTICAST_ALL`` = 0: by default a socket
bound to the port hears every group any process joined on it), with a deep receive
queue. The UDP port is python-can's ``port`` option, from its own configuration. The
group is IPv4 (239.0.0.0/8): the loopback interface carries no IPv6 multicast.
"""

from __future__ import annotations

import socket
import sys
from typing import Any

import can
from can.interfaces.udp_multicast.bus import GeneralPurposeUdpMulticastBus, UdpMulticastBus
from can.interfaces.udp_multicast.utils import is_msgpack_installed

from drivers.errors import DeviceNotFound, UsageError

# Linux socket options that Python's socket module does not name.
_IP_MULTICAST_ALL = 49
_SO_TIMESTAMPNS = 35
# Receive queue of a udp_multicast bus (the kernel caps it at net.core.rmem_max). With the
# default ~200 KiB a reader stalled 1.5 s at 200 Hz lost ~120 samples, unseen: the 4-bit
# counter hides gaps of 16 or more (tests/hil/test_can_cross_process.py).
UDP_RCVBUF_BYTES = 4 << 20


def parse_can_url(url: str) -> tuple[str, str]:
    """``can://<interface>/<channel>`` -> (interface, channel)."""
    if not url or not url.startswith("can://") or "/" not in url[6:]:
        raise UsageError(f"CAN port '{url}': expected can://<interface>/<channel>, "
                         "for example can://virtual/bench")
    interface, _, channel = url[6:].partition("/")
    if not interface or not channel:
        raise UsageError(f"CAN port '{url}': expected can://<interface>/<channel>")
    return interface, channel


def open_bus(url: str, **kwargs: Any) -> can.BusABC:
    """Open the python-can bus named by a ``can://`` URL; one-line error if it fails."""
    interface, channel = parse_can_url(url)
    if interface not in can.VALID_INTERFACES:
        raise UsageError(f"CAN port '{url}': unknown interface '{interface}'; expected one "
                         f"of {', '.join(sorted(can.VALID_INTERFACES))}")
    if interface == "udp_multicast":
        _check_ipv4_group(url, channel)
    try:
        if interface == "udp_multicast":
            return _open_loopback_multicast(channel, kwargs)
        if interface == "virtual":
            kwargs.setdefault("receive_own_messages", False)
        return can.Bus(interface=interface, channel=channel, **kwargs)
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        cause = exc.__cause__
        if cause is not None and str(cause):
            reason += f": {str(cause).splitlines()[0]}"
        raise DeviceNotFound(f"CAN port '{url}': cannot open ({reason})") from None


def _check_ipv4_group(url: str, channel: str) -> None:
    try:
        socket.inet_aton(channel)
        ipv4 = channel.count(".") == 3 and 224 <= int(channel.split(".")[0]) <= 239
    except (OSError, ValueError):
        ipv4 = False
    if not ipv4:
        raise UsageError(f"CAN port '{url}': expected an IPv4 multicast group such as "
                         "239.74.163.2 (the bus stays on the loopback interface, which "
                         "carries no IPv6 multicast)")


def _open_loopback_multicast(channel: str, kwargs: dict) -> can.BusABC:
    cfg = can.util.load_config(config={"interface": "udp_multicast", "channel": channel,
                                       **kwargs})
    cfg.pop("interface", None)
    return LoopbackMulticastBus(cfg.pop("channel", channel), **cfg)


class _LoopbackGroup(GeneralPurposeUdpMulticastBus):
    """python-can's multicast socket handler with a socket that stays on the host."""

    def _create_socket(self, address_family: socket.AddressFamily) -> socket.socket:
        sock = socket.socket(address_family, socket.SOCK_DGRAM)
        try:
            _configure_loopback(sock, self.group, self.port)
            try:
                sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
                self.timestamp_nanosecond = True
            except OSError:
                self.timestamp_nanosecond = False
            return sock
        except OSError as error:
            sock.close()
            raise can.CanInitializationError(
                f"could not open multicast group {self.group} on the loopback interface: "
                f"{error.strerror or error}") from error


def _configure_loopback(sock: socket.socket, group: str, port: int) -> None:
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    if hasattr(socket, "SO_REUSEPORT"):
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, UDP_RCVBUF_BYTES)
    except OSError:
        pass
    loopback = socket.inet_aton("127.0.0.1")
    sock.bind((group, port))
    sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, loopback)
    sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 0)
    sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
    sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
                    socket.inet_aton(group) + loopback)
    if sys.platform.startswith("linux"):
        sock.setsockopt(socket.IPPROTO_IP, _IP_MULTICAST_ALL, 0)


class LoopbackMulticastBus(UdpMulticastBus):
    """python-can's ``udp_multicast`` bus on a socket that stays on the host (module
    docstring); the same datagrams, so it talks to any udp_multicast bus on the host."""

    def __init__(self, channel: str = UdpMulticastBus.DEFAULT_GROUP_IPv4, port: int = 43113,
                 hop_limit: int = 0, receive_own_messages: bool = False, fd: bool = True,
                 **kwargs: Any) -> None:
        is_msgpack_installed()
        if receive_own_messages:
            raise can.CanInterfaceNotImplementedError(
                "receiving own messages is not implemented on udp_multicast")
        can.BusABC.__init__(self, channel, **kwargs)
        self._multicast = _LoopbackGroup(channel, int(port), int(hop_limit))
        self._can_protocol = can.CanProtocol.CAN_FD if fd else can.CanProtocol.CAN_20

"""The check of a serial port's name before it is opened: a device path or a pyserial
URL. A name that cannot be a port (empty, an unknown URL scheme, a TCP URL without a
host or with no port or one out of range, an option pyserial does not take) is a usage
error, told in one line, rather than what pyserial says of it (``'<=' not supported
between instances of 'int' and 'NoneType'`` for ``socket://host``), as a device fault.
A well-formed name that opens nothing stays the device's problem (``DeviceNotFound``).
"""

from __future__ import annotations

import importlib.util
import urllib.parse

from drivers.errors import UsageError

EXPECTED = ("expected a device path (/dev/ttyUSB0) or a pyserial URL "
            "(socket://HOST:PORT, rfc2217://HOST:PORT, loop://)")
# the options pyserial's TCP handlers take after "?"
TCP_OPTIONS = {"socket": {"logging"},
               "rfc2217": {"logging", "ign_set_control", "poll_modem", "timeout"}}


def check_port_url(url: str, what: str) -> None:
    """UsageError (exit 2) naming ``what`` (e.g. "IMU port") and ``url`` when ``url``
    cannot name a serial port; nothing when it can."""
    if not url or not url.strip():
        raise UsageError(f"{what} {url!r}: empty; {EXPECTED}")
    if "://" not in url:
        return  # a device path: whether it exists is the opening's to say
    scheme = url.split("://", 1)[0].lower()
    if not scheme.isidentifier() or importlib.util.find_spec(
            f"serial.urlhandler.protocol_{scheme}") is None:
        raise UsageError(f"{what} '{url}': unknown URL scheme '{scheme}://'; {EXPECTED}")
    if scheme not in TCP_OPTIONS:
        return
    parts = urllib.parse.urlsplit(url)
    try:
        port = parts.port
    except ValueError:
        port = -1
    if not parts.hostname or port is None or not 1 <= port <= 65535:
        raise UsageError(f"{what} '{url}': expected {scheme}://HOST:PORT with a port of "
                         "1 to 65535")
    unknown = sorted(set(urllib.parse.parse_qs(parts.query, keep_blank_values=True))
                     - TCP_OPTIONS[scheme])
    if unknown:
        raise UsageError(f"{what} '{url}': unknown option '{unknown[0]}'; {scheme}:// "
                         f"takes {', '.join(sorted(TCP_OPTIONS[scheme]))}")

"""Errors raised by drivers and simulated devices. Each message is one line that names
the device or value and says what was expected; the CLI prints it without a traceback."""

from __future__ import annotations


class DeviceError(Exception):
    """A hardware problem: the CLI exits 4 (cli.md)."""


class DeviceNotFound(DeviceError):
    """A port or bus that cannot be opened."""


class DeviceTimeout(DeviceError):
    """A device that did not answer within its timeout."""


class ProtocolError(DeviceError):
    """Bytes that do not follow the protocol (wrong baud rate, wrong device)."""


class ImuSilent(DeviceTimeout):
    """No IMU sample for longer than the allowed silence."""


class TableError(DeviceError):
    """The turntable answered ``ERR <code> <text>``, or its drive reported a fault."""

    def __init__(self, message: str, code: int | None = None) -> None:
        super().__init__(message)
        self.code = code


class LimitExceeded(TableError):
    """A demand beyond a table limit (``ERR 4``): refused, never clipped."""

    def __init__(self, message: str) -> None:
        super().__init__(message, code=4)


class InterlockOpen(TableError):
    """Axis not ready: interlock open or wrong mode (``ERR 3``)."""

    def __init__(self, message: str) -> None:
        super().__init__(message, code=3)


def refusal(message: str, code: int | None) -> TableError:
    """The error for a table's refusal by its wire-protocols.md code: 4 a limit, 3 an
    interlock, any other (or None) a plain ``TableError`` carrying it."""
    if code == 4:
        return LimitExceeded(message)
    if code == 3:
        return InterlockOpen(message)
    return TableError(message, code=code)


class UsageError(ValueError):
    """Bad argument to a driver (unknown protocol, malformed URL): the CLI exits 2."""

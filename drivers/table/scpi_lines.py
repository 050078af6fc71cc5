"""The lines of the ``scpi-table`` language as the driver (drivers/table/scpi.py) writes
and reads them: numbers as the table reads them, ``ERR`` and status replies, and a
request of command lines on its way."""

from __future__ import annotations

from dataclasses import dataclass

from drivers.errors import DeviceError
from drivers.replies import ReplyWait


def scpi_number(value: float) -> str:
    """A number as the table reads it: fixed point, microdegree resolution."""
    return f"{float(value):.6f}"


def parse_error_reply(reply: str) -> tuple[int, str] | None:
    """``ERR <code> <text>`` -> (code, text); anything else -> None."""
    if not reply.startswith("ERR"):
        return None
    parts = reply.split(maxsplit=2)
    try:
        code = int(parts[1])
    except (IndexError, ValueError):
        code = 0
    return code, parts[2] if len(parts) > 2 else ""


def parse_state(reply: str) -> tuple[str, int]:
    """A ``:read:status?`` reply -> (state, fault code); ValueError if it is none."""
    if reply.startswith("Fault"):
        code = reply.partition(":")[2].strip()
        return "Fault", int(code) if code.isdigit() else 0
    if reply not in ("InPosition", "Moving", "Stopped"):
        raise ValueError(reply)
    return reply, 0


@dataclass(eq=False)
class InFlight:
    """Command lines sent in one write, and (once read) their replies or the failure."""

    commands: tuple[str, ...]
    wait: ReplyWait
    at_s: float | None = None  # the IMU time its log entries carry (None: when read)
    unwritten: bytes | None = None  # a pinned reading's lines, not written yet
    replies: list[str] | None = None
    error: DeviceError | None = None

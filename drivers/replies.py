"""Waiting for a device's reply: on the wall clock for real hardware, and in a lockstep
simulation on the simulated device's word (drivers/sim/lockstep.py), so a busy host
never turns a late reply into a timeout while a no-reply fault drill still times out.

A simulated device that receives a command and chooses not to answer it tells the
``SimLink`` (``note_unanswered``); the driver's wait then ends at once, as the wall-clock
timeout would have. A reply that is only late is waited for, up to ``SIM_BACKSTOP_S``
(a device thread that died)."""

from __future__ import annotations

import time
from typing import Protocol

SIM_POLL_S = 0.05
SIM_BACKSTOP_S = 60.0


class SimLink(Protocol):
    """The host's side of the simulated sync line, as the drivers see it."""

    def unanswered(self, device: str) -> int:
        """Commands ``device`` ("imu", "table") chose not to answer so far."""
        ...

    def pins_commands(self, device: str) -> bool:
        """True when ``device`` acts on each command line at the host's present when it
        was sent (``pin_commands`` before the write), however late it reads the line:
        then requests may be on their way while the host processes on."""
        ...

    def pin_commands(self, device: str, lines: int, at_slot: int | None = None) -> None:
        """The next ``lines`` command lines (or request frames) written to ``device`` act
        at the host's present, or at ``at_slot``, a present read before (``horizon_slot``)
        and held since (``keep_history_from``)."""
        ...

    def horizon_slot(self) -> int:
        """The host's present as the simulated devices see it."""
        ...

    def keep_history_from(self, slot: int | None) -> None:
        """The devices keep their motion from ``slot`` on (None: from the present), for
        requests that will be pinned there."""
        ...

    def unpin_commands(self, device: str, lines: int) -> None:
        """The last ``lines`` lines pinned for ``device`` will not be written after all."""
        ...


class ReplyWait:
    """One wait for one reply: create it before the command is sent."""

    def __init__(self, timeout_s: float, link: SimLink | None = None,
                 device: str = "table") -> None:
        self.link, self.device = link, device
        self._seen = link.unanswered(device) if link is not None else 0
        self.timeout_s = float(timeout_s)
        self.budget_s = self.timeout_s if link is None else SIM_BACKSTOP_S
        self.deadline = time.monotonic() + self.budget_s

    def refused(self) -> bool:
        """The simulated device said it will not answer."""
        return self.link is not None and self.link.unanswered(self.device) > self._seen

    def expired(self) -> bool:
        """The reply will not come: the timeout has passed, or the device said so."""
        return self.refused() or time.monotonic() >= self.deadline

    @property
    def limit_s(self) -> float:
        """The wait an expired reply names: the device's timeout, or in simulation the
        backstop when the device neither answered nor said it would not."""
        return self.timeout_s if self.refused() else self.budget_s

    def slice_s(self) -> float:
        """How long the next blocking read may wait (short in simulation, to look again)."""
        left = max(self.deadline - time.monotonic(), 0.0)
        return left if self.link is None else min(left, SIM_POLL_S)

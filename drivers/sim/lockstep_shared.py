"""The shared block under the lockstep clock (drivers/sim/lockstep.py): int64 fields,
made in shared memory when a multiprocessing context is given, so a device process
forked after it shares them, and one lock whose wait the host bounds by looking at the
device process's life; and the ring of pinned command slots in the same block."""

from __future__ import annotations

import ctypes
import threading
import time
from collections.abc import Callable
from typing import Any

from drivers.errors import DeviceError

PEER_CHECK_S = 1.0  # how long the host waits for the lock before it looks at the peer
PEER_POLL_S = 0.02  # wall seconds between two looks at the peer's life


class Field:
    """One int64 of the shared block, as an attribute."""

    def __init__(self, index: int) -> None:
        self.index = index

    def __get__(self, obj: Any, owner: Any = None) -> int:
        return obj._v[self.index]

    def __set__(self, obj: Any, value: int) -> None:
        obj._v[self.index] = value


class _Held:
    """``with block._held``: the block's lock. On the host's side of a device process
    the wait is bounded: a peer that died (maybe holding the lock) is a DeviceError."""

    __slots__ = ("block",)

    def __init__(self, block: SharedBlock) -> None:
        self.block = block

    def __enter__(self) -> None:
        block = self.block
        lock = block._lock
        if block._peer is None:
            lock.acquire()
            return
        while not lock.acquire(True, PEER_CHECK_S):
            block.check_peer()

    def __exit__(self, *exc: object) -> None:
        self.block._lock.release()


class SharedBlock:
    """``n_fields`` int64 and their lock: in this process, or with a multiprocessing
    ``context`` in shared memory; subclasses name the fields with ``Field``."""

    def __init__(self, n_fields: int, context: Any = None) -> None:
        if context is None:
            self._v: Any = (ctypes.c_int64 * n_fields)()
            self._lock: Any = threading.Lock()
        else:
            self._v = context.RawArray(ctypes.c_int64, n_fields)
            self._lock = context.Lock()
        self._shared = context is not None
        self._held = _Held(self)
        self._peer: Callable[[], str | None] | None = None
        self._peer_next_s = 0.0  # wall time of the next look at the peer

    def watch_peer(self, dead: Callable[[], str | None] | None) -> None:
        """The host's side of a block shared with a device process: ``dead()`` says why
        the peer is gone (None while it runs); a lock it cannot get for
        ``PEER_CHECK_S`` and ``check_peer`` then raise a DeviceError saying so."""
        self._peer = dead
        self._peer_next_s = 0.0

    def peer_ended(self) -> None:
        """The device process sharing the block has ended: stop watching it. Killed while
        it held the lock, it left it held for ever; the host, alone with the block now,
        then goes on with a lock of its own instead of waiting for it."""
        self._peer = None
        if not self._shared:
            return
        if self._lock.acquire(True, PEER_CHECK_S):
            self._lock.release()
        else:
            self._lock = threading.Lock()

    def check_peer(self) -> None:
        """Raise a DeviceError if the watched device process is gone (looked at every
        ``PEER_POLL_S`` of wall time at most: the host asks at every read)."""
        if self._peer is None:
            return
        now = time.monotonic()
        if now < self._peer_next_s:
            return
        self._peer_next_s = now + PEER_POLL_S
        why = self._peer()
        if why is not None:
            raise DeviceError(why)


PIN_RING = 256  # command lines pinned and not yet handled, at most


class PinnedCommands(SharedBlock):
    """A ``SharedBlock`` whose last fields are a ring of pinned command slots, in the
    order the host sent the lines: the host pins each line it writes to the table at its
    present (``pin_lines``), the table looks at the oldest pin while it handles a line and
    takes it after (``line_pin``, ``take_line_pin``). A line then acts at the host's
    present when it was sent, however much the host has processed before the table reads
    it, so the host need not wait for a reply before it goes on (drivers/table/scpi.py,
    drivers/table/cia402_link.py).
    Only a table that says so (``pins_honoured``) takes pins: a timed fault drill fires
    at the world time where the table reads its next line, so with one armed the host
    waits for each reply, as without pins."""

    def __init__(self, n_fields: int, context: Any = None) -> None:
        self._pin0 = n_fields  # written, taken, honoured, then the ring
        super().__init__(n_fields + 3 + PIN_RING, context)

    def honour_pins(self, honoured: bool) -> None:
        """The table's word: it takes one pin for each line it handles (or, False, none)."""
        with self._held:
            self._v[self._pin0 + 2] = int(bool(honoured))

    def pins_honoured(self) -> bool:
        """True when the table takes the pins (the host may then pin its lines)."""
        with self._held:
            return bool(self._v[self._pin0 + 2])

    def pin_lines(self, slot: int, lines: int) -> None:
        """The host's next ``lines`` command lines act at world slot ``slot``."""
        v, p = self._v, self._pin0
        with self._held:
            written = v[p]
            if written + lines - v[p + 1] > PIN_RING:
                raise DeviceError(f"simulated table: more than {PIN_RING} command lines "
                                  "sent and not handled")
            for i in range(written, written + lines):
                v[p + 3 + i % PIN_RING] = slot
            v[p] = written + lines

    def unpin_lines(self, lines: int) -> None:
        """The host's last ``lines`` pinned lines were never written (dropped)."""
        v, p = self._v, self._pin0
        with self._held:
            v[p] -= min(int(lines), v[p] - v[p + 1])

    def line_pin(self) -> int | None:
        """The slot of the oldest line pinned and not handled yet (None: none is)."""
        v, p = self._v, self._pin0
        with self._held:
            taken = v[p + 1]
            return int(v[p + 3 + taken % PIN_RING]) if taken < v[p] else None

    def take_line_pin(self) -> None:
        """The table has handled the oldest pinned line."""
        v, p = self._v, self._pin0
        with self._held:
            if v[p + 1] < v[p]:
                v[p + 1] += 1

"""What the two table emulators share: fault knobs, and a clock that steps the world in
real time when no IMU emulator is there to do it."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field


@dataclass
class TableFaults:
    """Fault knobs of a simulated table (times are world time, s).

    - ``no_reply_after_commands``: answer that many commands, then go silent.
    - ``no_reply_from_s``: go silent from this world time on.
    - ``refuse_commands``: command heads (``":demand:rate"``, or CiA 402 object indices
      like ``"0x607A"``) refused with ``refuse_code``.
    - ``fault_at_s`` / ``fault_axis`` / ``fault_code``: latch a drive fault.
    - ``interlock_trip_at_s`` / ``interlock_trip_axis``: the interlock opens by itself.
    """

    no_reply_after_commands: int | None = None
    no_reply_from_s: float | None = None
    refuse_commands: tuple[str, ...] = ()
    refuse_code: int = 3
    fault_at_s: float | None = None
    fault_axis: int = 1
    fault_code: int = 7
    interlock_trip_at_s: float | None = None
    interlock_trip_axis: int = 1
    _fault_done: bool = field(default=False, repr=False)
    _trip_done: bool = field(default=False, repr=False)
    _commands: int = field(default=0, repr=False)

    def count_and_check_silent(self, now_s: float) -> bool:
        """Count one command; True if the table must not answer it."""
        self._commands += 1
        if (self.no_reply_after_commands is not None
                and self._commands > self.no_reply_after_commands):
            return True
        return self.no_reply_from_s is not None and now_s >= self.no_reply_from_s

    def armed(self) -> bool:
        """True when any drill is set (answers then depend on when a line is read)."""
        return (self.no_reply_after_commands is not None or self.no_reply_from_s is not None
                or bool(self.refuse_commands) or self.fault_at_s is not None
                or self.interlock_trip_at_s is not None)

    def next_due_s(self) -> float | None:
        """World time of the earliest timed fault not fired yet (None: none is left)."""
        times = [t for t, done in ((self.fault_at_s, self._fault_done),
                                   (self.interlock_trip_at_s, self._trip_done))
                 if t is not None and not done]
        return min(times) if times else None

    def due_events(self, now_s: float) -> list[tuple[str, int, int]]:
        """The timed faults that fall due at ``now_s``, each once:
        ``("fault", axis, code)`` or ``("interlock", axis, 0)``."""
        events = []
        if self.fault_at_s is not None and not self._fault_done and now_s >= self.fault_at_s:
            self._fault_done = True
            events.append(("fault", int(self.fault_axis), int(self.fault_code)))
        if (self.interlock_trip_at_s is not None and not self._trip_done
                and now_s >= self.interlock_trip_at_s):
            self._trip_done = True
            events.append(("interlock", int(self.interlock_trip_axis), 0))
        return events


class WorldClock:
    """Steps ``world`` from a background thread at ``speed`` times real time.

    In the simulator time advances only when the world is stepped, normally by the IMU
    emulator as its samples are read. A table served alone (``bench sim serve table``,
    table tests) needs this clock instead. ``on_tick()`` runs after every step.

    The table's present is the wall clock, not the last step: the clock is attached to
    the world as its command clock (``World.command_time_s``: ``command_slot``), so
    a command acts, and a status reads, at the wall-clock time it is handled (to one
    sample), however late the stepping thread runs. The world's kernel is loaded before
    the clock starts, so the first step does not lag either.
    """

    def __init__(self, world, rate_hz: float, speed: float = 1.0, tick_s: float = 0.005,
                 on_tick=None) -> None:
        if speed <= 0 or rate_hz <= 0:
            raise ValueError(f"WorldClock needs positive rate_hz and speed, got {rate_hz}, "
                             f"{speed}")
        self.world = world
        self.rate_hz = float(rate_hz)
        self.speed = float(speed)
        self.tick_s = tick_s
        self.on_tick = on_tick
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.samples = 0
        self._t0: float | None = None
        self._slot0 = 0

    def horizon_slot(self) -> int:
        """The world slot whose start is the present (wall clock x speed)."""
        if self._t0 is None:
            return self._slot0
        return self._slot0 + int((time.monotonic() - self._t0) * self.speed * self.rate_hz)

    def command_slot(self, world_slot: int) -> int:
        """The slot a command acts at: the present, or the world's own time if the
        stepping thread has got further (``World.command_time_s``)."""
        return max(self.horizon_slot(), int(world_slot))

    def note_unanswered(self, device: str) -> None:
        """Nobody to tell: a served table's client times out on its own wall clock."""

    def set_barrier(self, slot: int | None) -> None:
        """Nothing to bound: the world runs on the wall clock, and a timed fault falls due
        at the present, which the world is never beyond (``command_slot``)."""

    def honour_pins(self, honoured: bool) -> None:
        """No host pins its lines on the wall clock: each acts when it is handled."""

    def line_pin(self) -> int | None:
        return None

    def take_line_pin(self) -> None:
        """Nothing was pinned."""

    def history_slot(self) -> int | None:
        return None

    def start(self) -> WorldClock:
        self.world.step(0)  # load (on a cold cache: compile) the kernel before time runs
        self._slot0 = int(self.world.sample_index)
        self._t0 = time.monotonic()
        self.world.attach_host_clock(self)
        self._thread = threading.Thread(target=self._run, name="world-clock", daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        while not self._stop.is_set():
            due = self.horizon_slot() - self._slot0
            n = due - self.samples
            if n > 0:
                self.world.step(n)
                self.samples = due
                if self.on_tick is not None:
                    self.on_tick()
            self._stop.wait(self.tick_s)

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self.world.host_clock is self:
            self.world.attach_host_clock(None)

    def __enter__(self) -> WorldClock:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

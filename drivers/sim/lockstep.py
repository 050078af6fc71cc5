"""The lockstep host clock: a simulated sync line between the bench host and the
simulated devices, so a wire run in simulation is byte-identical run to run.

Real hardware has no such line: the IMU streams in real time and a table command lands
whenever the host's scheduling lets it. In simulation the world only advances as the
IMU emulator steps it, and without a common clock how far it has run ahead of the
host (the pty queue, the reader's batch) varies from run to run, and so does the world
time at which a table command acts.

``HostClock`` fixes that lead. The host (the runner) says how many IMU samples it has
processed (``advance``); the world may be produced up to ``horizon_slot()`` =
stream start + processed + ``lead_samples``, never further (the emulators
``wait_for_room``), and a table command acts at the horizon (``World.command_time_s``).
So the table's present is a pure function of what the host has processed: the IMU data
the host holds is ``lead`` old and the table answers "now", exactly as a real IMU's
data is a little older than the table's reply. Before ``begin()`` the horizon is slot
0: the world produces nothing while the driver configures the IMU, so the stream
starts at slot 0 whatever that exchange did.

The hold: a command acts at the processed samples plus the lead, so the world may be
produced further only where no command can change the motion. The host knows when that
is (its next move, the path's end) and says so with ``hold_until(n)``: it sends no
command that moves the table before it has processed ``n`` samples, so meanwhile every
axis follows the motion already commanded (a move under way, or a rest). The world may
then be produced up to ``limit_slot()`` = stream start + min(max(processed, n),
processed + ``max_ahead_samples``) + lead, while commands still act at
``horizon_slot()``, so no byte changes: a status still reads at the horizon (the
table's analytic motion is kept back to it, drivers/sim/world.py), and the emulator and
the host no longer wait on each other every quarter of a lead, in the long dwells nor
in the moves: there the emulator steps the world up to a quarter of the run-ahead at
a time, in blocks no larger than the host has in hand, so they double from the lead
after a command (``claim``). What may still change the motion before ``n``, the stop of an abort, a
drive fault, an open interlock, acts where the world has got to if that is beyond the
horizon with an axis in motion (``World.halt_time_s``): the samples already made show
the motion. A timed table drill (``set_barrier``) keeps the world from being made past
its time ahead of the horizon until it has fired, so the drill acts at the horizon,
the same sample every run. ``max_ahead_samples`` (10 s) keeps the run-ahead well
inside the truth the simulated hardware keeps for the recording
(bench/hardware/simulated.py, 60 s). A hold at rest (``hold_until(n, at_rest=True)``:
every move so far verified in position) may run ``rest_ahead_samples`` (40 s) ahead:
there not even an abort's stop changes the motion, and the two sides hand over a
quarter of that at a time.

The pins: each line (each SDO request frame) the host writes to a table without fault
drills is pinned at the horizon it was asked at (``pin_commands``;
lockstep_shared.PinnedCommands), and the table reads it at that slot, however far the
host has processed meanwhile; the world keeps the table's motion from the oldest pin,
or from a present the host still means to pin at (``keep_history_from``). So the host
need not wait for a monitoring reading's reply before it goes on: several are on
their way at once (drivers/table/scpi.py, drivers/table/cia402.py), with the bytes of
a run that waits for each. A timed drill fires where the table reads its next line,
and the world may then be made beyond a pinned slot: with one armed the table takes
no pins.

The lead: ``default_lead_samples(rate_hz)`` = max(32, round(0.5 s x rate)), 100
samples at 200 Hz. It must stay well inside the 1.5 s rests the alignment paths leave
after each turn (the table starts a move ``lead`` after the IMU time the runner
issued it), and it bounds the samples in flight between the emulator and the host: too
small and the two threads wake each other for every few samples. 0.5 s is about the
depth of a pty's queue (112 kvh1750 frames), the most a free-running stream could be
ahead of its reader.

The line also carries what the simulated devices know and a host on a busy machine
cannot tell from the wall clock, so that in simulation the silence and no-reply checks
follow the simulated devices, not the host's scheduling:

- ``note_produced``: how far the IMU emulator has stepped the world and how many stream
  bytes it has put on the wire. When it has produced up to the limit and the host has
  received every byte (``stalled_samples``), nothing moves until the host does: if the
  host has processed all it received, the device is silent in its own time, and the
  host lets simulated time pass (``let_time_pass``) until the silence exceeds its limit
  or samples come again. Each of these states is a fixed point of both threads, so the
  outcome does not depend on scheduling.
- ``note_unanswered``: a command a simulated device received and chose not to answer
  (a no-reply fault drill, a mute IMU): the driver's reply timeout then ends at once;
  a reply that is merely late (a starved emulator thread) is waited for.

The state is one block of int64 under one lock (drivers/sim/lockstep_shared.py); made
with a multiprocessing context it lives in shared memory, so a device process forked
after it (a wire run's simulated devices, bench/hardware/device_process.py) shares the
very same clock. An emulator that waits for room waits on a semaphore the host posts
once the room is there: the host never waits for the emulator to wake.
"""

from __future__ import annotations

import threading
from typing import Any

from drivers.sim.lockstep_shared import Field as _Field
from drivers.sim.lockstep_shared import PinnedCommands

__all__ = ["HostClock", "default_lead_samples"]

# the shared state: one int64 each (-1: none), so a clock made with a multiprocessing
# context (``HostClock(..., context=ctx)``) is the same clock in both processes
_FIELDS = ("begun", "host_samples", "start_slot", "hold_samples", "wake_slot",
           "produced_slot", "sent_bytes", "silence_first", "silence_end",
           "unanswered_imu", "unanswered_table", "barrier_slot", "hold_at_rest",
           "history_slot")
_DEVICES = {"imu": "_unanswered_imu", "table": "_unanswered_table"}


def default_lead_samples(rate_hz: float) -> int:
    """0.5 s of samples, at least 32 (see the module docstring)."""
    return max(32, int(round(0.5 * float(rate_hz))))


MAX_AHEAD_S = 10.0  # how far a hold lets the world run beyond the processed samples
REST_AHEAD_S = 40.0  # the same for a hold at rest, well inside the 60 s of truth kept


def default_max_ahead_samples(rate_hz: float, ahead_s: float = MAX_AHEAD_S) -> int:
    """``ahead_s`` (a hold's run-ahead) in samples, at least 1."""
    return max(1, int(round(ahead_s * float(rate_hz))))


class HostClock(PinnedCommands):
    """How far the simulated world may run ahead of the host; thread-safe. Made with a
    multiprocessing ``context`` (its shared block, lock and wake-up semaphore come from
    there), it is shared by a process forked after it (bench/hardware/device_process.py)."""

    _begun = _Field(0)
    _host_samples = _Field(1)
    _start_slot = _Field(2)
    _hold_samples = _Field(3)  # no motion command before the host has processed these
    _wake_slot = _Field(4)  # the limit a waiting emulator needs, -1: none
    _produced_slot = _Field(5)  # world slot the IMU emulator has stepped to
    _sent_bytes = _Field(6)  # stream bytes it has written since the stream start
    _silence_first = _Field(7)  # world slots [first, end) the IMU will not send, -1: none
    _silence_end = _Field(8)
    _unanswered_imu = _Field(9)
    _unanswered_table = _Field(10)
    _barrier_slot = _Field(11)  # not produced past this slot ahead of the horizon, -1: none
    _hold_at_rest = _Field(12)  # 1: every axis at rest through the hold
    _history_slot = _Field(13)  # the world keeps its motion from here on, -1: the horizon

    def __init__(self, rate_hz: float, lead_samples: int | None = None,
                 max_ahead_samples: int | None = None, *, context: Any = None,
                 rest_ahead_samples: int | None = None) -> None:
        if not rate_hz > 0:
            raise ValueError(f"HostClock rate_hz={rate_hz!r} must be > 0")
        lead = default_lead_samples(rate_hz) if lead_samples is None else int(lead_samples)
        if lead < 1:
            raise ValueError(f"HostClock lead_samples={lead_samples!r} must be >= 1")
        self.rate_hz = float(rate_hz)
        self.lead_samples = lead
        self.max_ahead_samples = default_max_ahead_samples(rate_hz) \
            if max_ahead_samples is None else max(int(max_ahead_samples), 0)
        self.rest_ahead_samples = default_max_ahead_samples(rate_hz, REST_AHEAD_S) \
            if rest_ahead_samples is None else max(int(rest_ahead_samples), 0)
        super().__init__(len(_FIELDS), context)
        self._wake: Any = threading.Semaphore(0) if context is None else context.Semaphore(0)
        self._wake_slot = self._silence_first = self._silence_end = self._barrier_slot = -1
        self._history_slot = -1
        self._hold_said = (-1, 0)  # the host's last hold_until (only the host writes it)

    # -- the devices' side ---------------------------------------------------------------
    def set_stream_start(self, slot: int) -> None:
        """The world slot of the stream's sample 0 (the IMU emulator, when its stream
        (re)starts). Before ``begin()`` it is 0: nothing has been produced."""
        with self._held:
            self._start_slot = int(slot)
            self._produced_slot = int(slot)
            self._sent_bytes = 0

    def set_silence(self, slots: tuple[int, int] | None) -> None:
        """World slots [first, end) the IMU emulator will not send (a silence drill).
        The host must meet a silence as it comes, by the stall below, so a hold does not
        let the world be made into it ahead of the horizon."""
        with self._held:
            first, end = (-1, -1) if slots is None else (int(slots[0]), int(slots[1]))
            self._silence_first, self._silence_end = first, end

    def set_barrier(self, slot: int | None) -> None:
        """The table emulator's next timed drill falls due at world ``slot`` (None: no
        drill is left): the world is not made past it ahead of the horizon, so the drill
        fires at a command's horizon with the world not beyond it, whatever the hold."""
        with self._held:
            self._barrier_slot = -1 if slot is None else max(int(slot), 0)
            self._wake_waiter()

    def note_produced(self, produced_slot: int, sent_bytes: int = 0) -> None:
        """The IMU emulator has stepped the world to ``produced_slot`` and has written
        ``sent_bytes`` more stream bytes, all of them already handed to the wire."""
        with self._held:
            self._produced_slot = max(self._produced_slot, int(produced_slot))
            self._sent_bytes += int(sent_bytes)

    def note_unanswered(self, device: str) -> None:
        """A simulated ``device`` ("imu", "table") received a command and will not answer."""
        with self._held:
            field = _DEVICES[device]
            setattr(self, field, getattr(self, field) + 1)

    def stream_start_slot(self) -> int:
        """The world slot of the stream's sample 0 (``set_stream_start``)."""
        with self._held:
            return self._start_slot

    def horizon_slot(self) -> int:
        """The slot whose start is the table's present: a command acts there and a
        status reads there (``World.command_time_s``); 0 before ``begin()``."""
        with self._held:
            return self._horizon()

    def _horizon(self, host_samples: int | None = None) -> int:
        """The horizon now, or once the host has processed ``host_samples``."""
        if not self._begun:
            return 0
        host = self._host_samples if host_samples is None else host_samples
        return self._start_slot + host + self.lead_samples

    def limit_slot(self) -> int:
        """The world slot the world may be produced up to (exclusive): the horizon, or
        further during a hold (``hold_until``); 0 before ``begin()``."""
        with self._held:
            return self._limit()

    def _limit(self, host_samples: int | None = None) -> int:
        """The limit now, or once the host has processed ``host_samples``."""
        if not self._begun:
            return 0
        host = self._host_samples if host_samples is None else host_samples
        cap = self.rest_ahead_samples if self._hold_at_rest else self.max_ahead_samples
        ahead = min(max(self._hold_samples, host), host + cap)
        limit = self._start_slot + ahead + self.lead_samples
        horizon = self._horizon(host)
        if self._silence_first >= 0 and self._produced_slot < self._silence_end:
            limit = min(limit, max(horizon, self._silence_first))
        if self._barrier_slot >= 0:
            limit = min(limit, max(horizon, self._barrier_slot))
        return limit

    def command_slot(self, world_slot: int) -> int:
        """The slot a command acts at when the world has been stepped to ``world_slot``:
        the horizon (the world is beyond it only during a hold, when no command changes
        the motion; a halt of an axis moving there acts where the world has got to,
        World.halt_time_s)."""
        return self.horizon_slot()

    def horizon_time_s(self) -> float:
        """The horizon as world time, s."""
        return self.horizon_slot() / self.rate_hz

    def room(self, produced_slot: int) -> int:
        """Slots that may be produced now when the world has produced ``produced_slot``."""
        return max(self.limit_slot() - int(produced_slot), 0)

    def wait_for_room(self, produced_slot: int, min_samples: int = 1,
                      timeout_s: float = 0.005) -> int:
        """Wait until at least ``min_samples`` slots may be produced (or ``timeout_s``);
        return the room, maybe less than asked (0 on a timeout with no room). The short
        timeout lets the caller poll its port and its stop flag."""
        produced = int(produced_slot)
        need = max(int(min_samples), 1)
        with self._held:
            room = self._limit() - produced
            if room >= need:
                return room
            while self._wake.acquire(False):  # a wake-up that came after a timeout
                pass
            self._wake_slot = produced + need
        self._wake.acquire(True, timeout_s)
        with self._held:
            self._wake_slot = -1
            room = self._limit() - produced
        return max(room, 0)

    def claim(self, produced_slot: int) -> int:
        """Slots the world may be stepped now (the emulators' call). When fewer are free
        than a quarter of the span (the room once the host has processed all that is
        made: the lead, or in a hold up to the run-ahead), first wait (at most 5 ms) for
        that many, so the emulator and the host do not wake each other for every few
        samples while the host still has three quarters of the span to process. At most
        what the host has in hand, or the lead (see below)."""
        produced = int(produced_slot)
        with self._held:
            room = max(self._limit() - produced, 0)
            span = self._limit(max(self._host_samples, produced - self._start_slot)) - produced
        want = max(span // 4, 1)
        if room < want:
            room = self.wait_for_room(produced, want, timeout_s=0.005)
        with self._held:
            in_flight = produced - self._start_slot - self._host_samples
        # no more than the host has in hand: when it has nearly caught up (after a
        # command) the next samples come in a block it waits little for, then in doubling
        # ones, each made while the host processes the one before
        return min(room, max(in_flight, self.lead_samples))

    # -- the host's side -----------------------------------------------------------------
    def begin(self) -> None:
        """The host's stream starts: from now on the world may run ``lead`` ahead."""
        with self._held:
            self._begun = 1
            self._wake_waiter()

    @property
    def host_samples(self) -> int:
        """IMU samples the host has processed since the stream start."""
        return self._host_samples

    def advance(self, host_samples: int) -> None:
        """The host has processed ``host_samples`` IMU samples since the stream start
        (monotonic: a smaller value is ignored). Wakes a waiting emulator only once its
        room is there, so the threads do not ping-pong for every sample."""
        n = int(host_samples)
        with self._held:
            if n <= self._host_samples:
                return
            self._host_samples = n
            self._wake_if_room()

    def hold_until(self, host_samples: int, at_rest: bool = False) -> None:
        """The host sends no command that moves the table before it has processed
        ``host_samples`` samples, so every axis follows its commanded motion until then
        (``at_rest``: every axis rests): the world may run up to that many plus the lead
        (see the module docstring). A later call replaces it."""
        said = (max(int(host_samples), 0), int(bool(at_rest)))
        if said == self._hold_said:  # the host's own values: it alone writes them
            return
        self._hold_said = said
        with self._held:
            self._hold_samples, self._hold_at_rest = said
            self._wake_if_room()

    def _wake_if_room(self) -> None:
        if self._wake_slot >= 0 and self._limit() >= self._wake_slot:
            self._wake_waiter()

    def _wake_waiter(self) -> None:
        """Wake the emulator waiting for room, if one is (once: it looks again itself).
        A semaphore, not a condition: the host does not wait for the emulator to wake."""
        if self._wake_slot >= 0:
            self._wake_slot = -1
            self._wake.release()

    def pins_commands(self, device: str) -> bool:
        """True when the simulated ``device`` acts on each command line at the host's
        present when the line was sent (``pin_commands``; the table without a fault
        drill, lockstep_shared.PinnedCommands), so a reply's content does not depend on
        how much the host has processed before the device read the line."""
        return device == "table" and self.pins_honoured()

    def pin_commands(self, device: str, lines: int, at_slot: int | None = None) -> None:
        """The host's next ``lines`` command lines to ``device`` act at its present, the
        horizon, or at ``at_slot`` (the host's call, just before it writes them)."""
        if device == "table":
            self.pin_lines(self.horizon_slot() if at_slot is None else int(at_slot),
                           int(lines))

    def keep_history_from(self, slot: int | None) -> None:
        """The world keeps the table's motion from ``slot`` on (None: from the horizon):
        the host will pin requests there (a monitoring read asked for then)."""
        with self._held:
            self._history_slot = -1 if slot is None else int(slot)

    def history_slot(self) -> int | None:
        """Where the world keeps the table's motion from, if not the horizon."""
        with self._held:
            return None if self._history_slot < 0 else int(self._history_slot)

    def unpin_commands(self, device: str, lines: int) -> None:
        """The host's last ``lines`` pinned lines to ``device`` will not be written."""
        if device == "table":
            self.unpin_lines(int(lines))

    def unanswered(self, device: str) -> int:
        """Commands ``device`` chose not to answer so far (see ``note_unanswered``); asked
        before each command, so a device process that died is a DeviceError saying so."""
        self.check_peer()
        with self._held:
            return getattr(self, _DEVICES[device])

    def stalled_samples(self, received_bytes: int) -> int | None:
        """Stream samples the IMU emulator has produced, if it cannot go on until the host
        advances (it has produced up to the limit) and the host has received every byte
        it sent (``received_bytes``: the stream bytes the host's decoder took); else None."""
        with self._held:
            if not self._begun or self._produced_slot < self._limit():
                return None
            if int(received_bytes) < self._sent_bytes:
                return None
            return self._produced_slot - self._start_slot

    def let_time_pass(self, samples: int) -> None:
        """A host waiting on a silent simulated device: let the world run ``samples``
        slots beyond its limit, as wall time would pass for a real one (the horizon moves
        on, past a hold; commands act at the new horizon)."""
        with self._held:
            made = self._limit() - self._start_slot - self.lead_samples
            self._host_samples = max(self._host_samples, made) + max(int(samples), 0)
            self._wake_waiter()

    def progress_mark(self) -> tuple[int, int, int]:
        """Changes whenever a simulated device does anything (for a wall-clock backstop
        against a device thread that died); a device process that died is a DeviceError."""
        self.check_peer()
        with self._held:
            return (self._produced_slot, self._sent_bytes,
                    self._unanswered_imu + self._unanswered_table)

    def end_samples(self) -> int:
        """IMU samples (since the stream start) the world may be produced up to now:
        what a host that stops advancing will receive in total."""
        with self._held:
            return self._limit() - self._start_slot if self._begun else 0

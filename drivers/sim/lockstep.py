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
  bytes it has put on the wire. When it has produced up to the horizon and the host has
  received every byte (``stalled_samples``), nothing moves until the host does: if the
  host has processed all it received, the device is silent in its own time, and the
  host lets simulated time pass (``let_time_pass``) until the silence exceeds its limit
  or samples come again. Each of these states is a fixed point of both threads, so the
  outcome does not depend on scheduling.
- ``note_unanswered``: a command a simulated device received and chose not to answer
  (a no-reply fault drill, a mute IMU): the driver's reply timeout then ends at once;
  a reply that is merely late (a starved emulator thread) is waited for.
"""

from __future__ import annotations

import threading

__all__ = ["HostClock", "default_lead_samples"]


def default_lead_samples(rate_hz: float) -> int:
    """0.5 s of samples, at least 32 (see the module docstring)."""
    return max(32, int(round(0.5 * float(rate_hz))))


class HostClock:
    """How far the simulated world may run ahead of the host; thread-safe."""

    def __init__(self, rate_hz: float, lead_samples: int | None = None) -> None:
        if not rate_hz > 0:
            raise ValueError(f"HostClock rate_hz={rate_hz!r} must be > 0")
        lead = default_lead_samples(rate_hz) if lead_samples is None else int(lead_samples)
        if lead < 1:
            raise ValueError(f"HostClock lead_samples={lead_samples!r} must be >= 1")
        self.rate_hz = float(rate_hz)
        self.lead_samples = lead
        self._cond = threading.Condition()
        self._begun = False
        self._host_samples = 0
        self._start_slot = 0
        self._wake_slot: int | None = None  # the horizon a waiting emulator needs
        self._produced_slot = 0  # world slot the IMU emulator has stepped to
        self._sent_bytes = 0  # stream bytes it has written since the stream start
        self._unanswered: dict[str, int] = {}

    # -- the devices' side ---------------------------------------------------------------
    def set_stream_start(self, slot: int) -> None:
        """The world slot of the stream's sample 0 (the IMU emulator, when its stream
        (re)starts). Before ``begin()`` it is 0: nothing has been produced."""
        with self._cond:
            self._start_slot = int(slot)
            self._produced_slot = int(slot)
            self._sent_bytes = 0

    def note_produced(self, produced_slot: int, sent_bytes: int = 0) -> None:
        """The IMU emulator has stepped the world to ``produced_slot`` and has written
        ``sent_bytes`` more stream bytes, all of them already handed to the wire."""
        with self._cond:
            self._produced_slot = max(self._produced_slot, int(produced_slot))
            self._sent_bytes += int(sent_bytes)

    def note_unanswered(self, device: str) -> None:
        """A simulated ``device`` ("imu", "table") received a command and will not answer."""
        with self._cond:
            self._unanswered[device] = self._unanswered.get(device, 0) + 1

    def horizon_slot(self) -> int:
        """The world slot the world may be produced up to (exclusive), and the slot whose
        start is the table's present; 0 before ``begin()``."""
        with self._cond:
            return self._horizon()

    def _horizon(self) -> int:
        if not self._begun:
            return 0
        return self._start_slot + self._host_samples + self.lead_samples

    def horizon_time_s(self) -> float:
        """The horizon as world time, s."""
        return self.horizon_slot() / self.rate_hz

    def room(self, produced_slot: int) -> int:
        """Slots that may be produced now when the world has produced ``produced_slot``."""
        return max(self.horizon_slot() - int(produced_slot), 0)

    def wait_for_room(self, produced_slot: int, min_samples: int = 1,
                      timeout_s: float = 0.005) -> int:
        """Wait until at least ``min_samples`` slots may be produced (or ``timeout_s``);
        return the room, maybe less than asked (0 on a timeout with no room). The short
        timeout lets the caller poll its port and its stop flag."""
        produced = int(produced_slot)
        need = max(int(min_samples), 1)
        with self._cond:
            room = self._horizon() - produced
            if room < need:
                self._wake_slot = produced + need
                self._cond.wait(timeout_s)
                self._wake_slot = None
                room = self._horizon() - produced
        return max(room, 0)

    def claim(self, produced_slot: int) -> int:
        """Slots the world may be stepped now (the emulators' call); when fewer than a
        quarter of the lead are free, first wait (at most 5 ms) for that many, so the
        emulator and the host do not wake each other for every sample."""
        room = self.room(produced_slot)
        want = max(self.lead_samples // 4, 1)
        if room < want:
            room = self.wait_for_room(produced_slot, want, timeout_s=0.005)
        return room

    # -- the host's side -----------------------------------------------------------------
    def begin(self) -> None:
        """The host's stream starts: from now on the world may run ``lead`` ahead."""
        with self._cond:
            self._begun = True
            self._cond.notify_all()

    @property
    def host_samples(self) -> int:
        """IMU samples the host has processed since the stream start."""
        return self._host_samples

    def advance(self, host_samples: int) -> None:
        """The host has processed ``host_samples`` IMU samples since the stream start
        (monotonic: a smaller value is ignored). Wakes a waiting emulator only once its
        room is there, so the threads do not ping-pong for every sample."""
        n = int(host_samples)
        with self._cond:
            if n <= self._host_samples:
                return
            self._host_samples = n
            if self._wake_slot is not None and self._horizon() >= self._wake_slot:
                self._cond.notify_all()

    def unanswered(self, device: str) -> int:
        """Commands ``device`` chose not to answer so far (see ``note_unanswered``)."""
        with self._cond:
            return self._unanswered.get(device, 0)

    def stalled_samples(self, received_bytes: int) -> int | None:
        """Stream samples the IMU emulator has produced, if it cannot go on until the host
        advances (it has produced up to the horizon) and the host has received every byte
        it sent (``received_bytes``: the stream bytes the host's decoder took); else None."""
        with self._cond:
            if not self._begun or self._produced_slot < self._horizon():
                return None
            if int(received_bytes) < self._sent_bytes:
                return None
            return self._produced_slot - self._start_slot

    def let_time_pass(self, samples: int) -> None:
        """A host waiting on a silent simulated device: let the world run ``samples`` more
        slots, as wall time would pass for a real one (the horizon moves on; commands
        act at the new horizon)."""
        with self._cond:
            self._host_samples += max(int(samples), 0)
            self._cond.notify_all()

    def progress_mark(self) -> tuple[int, int, int]:
        """Changes whenever a simulated device does anything (for a wall-clock backstop
        against a device thread that died)."""
        with self._cond:
            return (self._produced_slot, self._sent_bytes, sum(self._unanswered.values()))

    def end_samples(self) -> int:
        """IMU samples (since the stream start) the world may be produced up to now:
        what a host that stops advancing will receive in total."""
        with self._cond:
            return self._horizon() - self._start_slot if self._begun else 0

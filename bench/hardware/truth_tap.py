"""The simulated truth a run's processing asks for: the World's C_r^n and gimbal angles
at each sample end of its recent samples, kept because the emulators run ahead of the
reader. ``TruthRing`` keeps them in a ring of slots; made with a multiprocessing context
it lives in shared memory, so the bench reads what a device process's world writes,
during the run and after the process has ended."""

from __future__ import annotations

import ctypes
import threading
from typing import Any

import numpy as np

LOCK_WAIT_S = 1.0  # longer than any write of a block holds the lock
_SPARE_SLOTS = 8192  # beyond keep_s: more than the largest block the emulators step


class TruthRing:
    """The truth of at least the last ``keep_slots`` world slots."""

    def __init__(self, keep_slots: int, context: Any = None) -> None:
        self.size = int(keep_slots) + _SPARE_SLOTS
        n = self.size * 11 + 2  # c_rn (9), inner, outer per slot; first kept, end
        if context is None:
            raw: Any = (ctypes.c_double * n)()
            self._lock: Any = threading.Lock()
        else:
            raw = context.RawArray(ctypes.c_double, n)
            self._lock = context.Lock()
        self._raw = raw  # keeps the memory alive
        block = np.frombuffer(raw, np.float64)
        self._c_rn = block[:self.size * 9].reshape(self.size, 3, 3)
        self._inner = block[self.size * 9:self.size * 10]
        self._outer = block[self.size * 10:self.size * 11]
        self._span = block[self.size * 11:]  # [first kept slot, one past the last]

    def add(self, first: int, c_rn: np.ndarray, inner: np.ndarray,
            outer: np.ndarray) -> None:
        """Keep the truth of slots first.. (they follow the last ones kept)."""
        n = len(inner)
        if n > self.size:
            first, c_rn, inner, outer = first + n - self.size, c_rn[-self.size:], \
                inner[-self.size:], outer[-self.size:]
            n = self.size
        with self._lock:
            lo, end = int(self._span[0]), int(self._span[1])
            if first != end:  # not contiguous: start again
                lo = first
            end = first + n
            self._span[0] = max(lo, end - self.size)
            at = first % self.size
            head = min(n, self.size - at)
            for dst, src in ((self._c_rn, c_rn), (self._inner, inner), (self._outer, outer)):
                dst[at:at + head] = src[:head]
                dst[:n - head] = src[head:]
            self._span[1] = end

    def end_slot(self) -> int:
        """One past the last slot kept (0: none)."""
        return int(self._span[1])

    def truth_at_slot(self, slot: int) -> dict | None:
        """{"c_rn", "inner_deg", "outer_deg"} at the end of world slot ``slot``, or None
        where it is not kept."""
        return self.truths_at_slots(np.array([slot]))[0]

    def truths_at_slots(self, slots: np.ndarray) -> list[dict | None]:
        """The truth at the end of each of ``slots`` (None where not kept), read under
        one hold of the lock."""
        slots = np.asarray(slots, dtype=np.int64)
        # the writer is another process: killed while it held the lock, it never gives
        # it back, and a truth that cannot be read is not at hand (never a hang)
        if not self._lock.acquire(True, LOCK_WAIT_S):
            return [None] * len(slots)
        try:
            kept = (self._span[0] <= slots) & (slots < self._span[1])
            i = slots[kept] % self.size
            c_rn, inner, outer = self._c_rn[i], self._inner[i].tolist(), self._outer[i].tolist()
        finally:
            self._lock.release()
        out: list[dict | None] = [None] * len(slots)
        for j, k in enumerate(np.flatnonzero(kept).tolist()):
            out[k] = {"c_rn": c_rn[j], "inner_deg": inner[j], "outer_deg": outer[j]}
        return out


def keep_slots(rate_hz: float, keep_s: float = 60.0) -> int:
    """The slots of ``keep_s`` seconds of truth."""
    return int(keep_s * float(rate_hz))


def tapped_world(settings: Any, tap: TruthRing | None = None) -> Any:
    """A World that also keeps the truth of its recent samples in ``tap`` (a new ring
    of 60 s if None; ``world.truth_at_slot``), so the truth at an IMU time the reader
    reaches later is still at hand, exactly at a sample end."""
    from drivers.sim.world import World

    class TappedWorld(World):
        def __init__(self, st: Any) -> None:
            super().__init__(st)
            self.tap = tap if tap is not None else TruthRing(keep_slots(self.rate_hz))

        def step(self, n: int) -> Any:
            s = super().step(n)
            if len(s):
                self.tap.add(int(s.index[0]), s.c_rn, s.inner_deg, s.outer_deg)
            return s

        def truth_at_slot(self, slot: int) -> dict | None:
            """{"c_rn", "inner_deg", "outer_deg"} at the end of world slot ``slot``."""
            return self.tap.truth_at_slot(slot)

        def truths_at_slots(self, slots: np.ndarray) -> list[dict | None]:
            return self.tap.truths_at_slots(slots)

    world = TappedWorld(settings)
    # Load (or compile, on a cold numba cache) the world kernel now, before any emulator
    # thread serves: a compile holds the GIL and would stall the table's first reply.
    world.step(0)
    return world

"""The simulated truth a run's processing asks for: the World's C_r^n and gimbal angles
of its recent samples, kept at each sample end because the emulators run ahead of the
reader. ``TruthTap`` holds them in blocks as the world steps; a copy in the bench
(a device-process run) is filled with blocks fetched from the device process."""

from __future__ import annotations

import threading
from collections import deque
from typing import Any

import numpy as np

Block = tuple[int, np.ndarray, np.ndarray, np.ndarray]  # first slot, c_rn, inner, outer


class TruthTap:
    """The truth of the last ``keep_slots`` world slots, in the blocks they were made."""

    def __init__(self, keep_slots: int) -> None:
        self.keep_slots = int(keep_slots)
        self._blocks: deque[Block] = deque()
        self._kept = 0
        self._lock = threading.Lock()

    def add(self, block: Block) -> None:
        """Keep one block (its slots follow the last block's); drop what is too old."""
        with self._lock:
            self._blocks.append(block)
            self._kept += len(block[1])
            while self._blocks and self._kept - len(self._blocks[0][1]) >= self.keep_slots:
                self._kept -= len(self._blocks.popleft()[1])

    def end_slot(self) -> int:
        """One past the last slot kept (0: none)."""
        with self._lock:
            if not self._blocks:
                return 0
            first, c_rn = self._blocks[-1][:2]
            return first + len(c_rn)

    def blocks_from(self, slot: int) -> list[Block]:
        """The kept blocks that end after ``slot``."""
        with self._lock:
            return [b for b in self._blocks if b[0] + len(b[1]) > slot]

    def truth_at_slot(self, slot: int) -> dict | None:
        """{"c_rn", "inner_deg", "outer_deg"} at the end of world slot ``slot``, or None
        where it is not kept."""
        with self._lock:
            for first, c_rn, inner, outer in reversed(self._blocks):
                if first <= slot < first + len(c_rn):
                    i = slot - first
                    return {"c_rn": np.array(c_rn[i]), "inner_deg": float(inner[i]),
                            "outer_deg": float(outer[i])}
                if first + len(c_rn) <= slot:
                    return None
        return None


def tapped_world(settings: Any, keep_s: float = 60.0) -> Any:
    """A World that also keeps the truth of its last ``keep_s`` seconds of samples in
    ``world.tap`` (``world.truth_at_slot``), so the truth at an IMU time the reader
    reaches later is still at hand, exactly at a sample end."""
    from drivers.sim.world import World

    class TappedWorld(World):
        def __init__(self, st: Any) -> None:
            super().__init__(st)
            self.tap = TruthTap(int(keep_s * self.rate_hz))

        def step(self, n: int) -> Any:
            s = super().step(n)
            if len(s):
                self.tap.add((int(s.index[0]), s.c_rn.copy(), s.inner_deg.copy(),
                              s.outer_deg.copy()))
            return s

        def truth_at_slot(self, slot: int) -> dict | None:
            """{"c_rn", "inner_deg", "outer_deg"} at the end of world slot ``slot``."""
            return self.tap.truth_at_slot(slot)

        def truth_blocks_from(self, slot: int) -> list[Block]:
            """The kept truth blocks that end after ``slot`` (for a copy elsewhere)."""
            return self.tap.blocks_from(slot)

    world = TappedWorld(settings)
    # Load (or compile, on a cold numba cache) the world kernel now, before any emulator
    # thread serves: a compile holds the GIL and would stall the table's first reply.
    world.step(0)
    return world

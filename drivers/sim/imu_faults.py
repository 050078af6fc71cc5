"""Fault injection for the IMU emulators: the knobs (``ImuFaults``), the record of what
was injected (``Injection``), and the seeded, chunking-invariant injector (``Faulter``).
Counting rules for the expected decoder counts are in docs/protocols.md."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from drivers.errors import UsageError

AXIS_NAMES = "xyz"


@dataclass
class ImuFaults:
    """Fault knobs: per-byte corruption probability, per-frame drop probability,
    silence (no frames) for ``silence_s`` of IMU time from ``silence_at_s``, and the
    wiring of the sensor axes: ``axes`` names, for the x, y and z the IMU reports, the
    sensor axis it carries, with an optional sign ("xyz" as built, "yxz" x and y
    swapped, "x-yz" y reversed)."""

    corrupt_rate: float = 0.0
    drop_rate: float = 0.0
    silence_at_s: float | None = None
    silence_s: float = 0.0
    seed: int = 0
    answer_commands: bool = True
    axes: str = AXIS_NAMES
    _map: tuple[list[int], np.ndarray] | None = field(default=None, init=False, repr=False,
                                                      compare=False)

    def __post_init__(self) -> None:
        self._map = _axis_map(self.axes)
        for name in ("corrupt_rate", "drop_rate"):
            v = getattr(self, name)
            if not 0.0 <= v < 1.0:
                raise UsageError(f"IMU fault {name} {v}: expected 0 <= rate < 1")
        if self.silence_s < 0:
            raise UsageError(f"IMU fault silence_s {self.silence_s}: expected >= 0")


    def remap(self, dtheta_rad: np.ndarray, dv_mps: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
        """The increments as the IMU reports them under the ``axes`` wiring."""
        if self._map is None:
            return dtheta_rad, dv_mps
        columns, signs = self._map
        return dtheta_rad[:, columns] * signs, dv_mps[:, columns] * signs


def _axis_map(axes: str) -> tuple[list[int], np.ndarray] | None:
    """(source column, sign) of each reported axis; None for the built wiring."""
    if axes == AXIS_NAMES:
        return None
    columns, signs, sign = [], [], 1.0
    for ch in axes:
        if ch in "+-":
            sign = -1.0 if ch == "-" else 1.0
            continue
        if ch not in AXIS_NAMES:
            break
        columns.append(AXIS_NAMES.index(ch))
        signs.append(sign)
        sign = 1.0
    if sorted(columns) != [0, 1, 2] or axes[-1:] in ("+", "-"):
        raise UsageError(f"IMU axes {axes!r}: expected x, y and z once each, in the order "
                         "the IMU reports them, each with an optional sign (e.g. yxz, x-yz)")
    return columns, np.array(signs)

@dataclass
class Injection:
    """What the emulator did, by sample slot."""

    sent: int = 0
    dropped: list[int] = field(default_factory=list)
    corrupted: list[int] = field(default_factory=list)       # slots with any bad byte
    header_broken: list[int] = field(default_factory=list)   # of those, header damaged
    silent: list[int] = field(default_factory=list)
    bytes_corrupted: int = 0
    stream_start_slot: int = 0                               # after the last =CONFIG,0

    def expected(self, first_slot: int | None = None, end_slot: int | None = None) -> dict:
        """Decoder counts for slots [first_slot, end_slot): every corrupted frame whose
        header survived is a CRC error; every slot with a dropped, corrupted or silent
        frame is a lost sample."""
        lo = self.stream_start_slot if first_slot is None else first_slot
        hi = end_slot if end_slot is not None else 1 << 62
        inside = lambda xs: [s for s in xs if lo <= s < hi]
        bad, broken = inside(self.corrupted), inside(self.header_broken)
        lost = set(inside(self.dropped)) | set(bad) | set(inside(self.silent))
        return {"crc_errors": len(bad) - len(broken), "lost_samples": len(lost),
                "dropped": len(inside(self.dropped)), "corrupted": len(bad),
                "header_broken": len(broken), "silent": len(inside(self.silent))}

    def to_dict(self) -> dict:
        return {"sent": self.sent, "dropped": self.dropped, "corrupted": self.corrupted,
                "header_broken": self.header_broken, "silent": self.silent,
                "bytes_corrupted": self.bytes_corrupted,
                "stream_start_slot": self.stream_start_slot,
                "expected": self.expected()}


class Faulter:
    """Applies ImuFaults to (n, L) frame bytes and records them in an Injection."""

    def __init__(self, faults: ImuFaults, rate_hz: float, header_len: int) -> None:
        self.f = faults
        ss = np.random.SeedSequence(faults.seed)
        self._byte_rng, self._drop_rng = (np.random.default_rng(s) for s in ss.spawn(2))
        self.rate_hz = rate_hz
        self.header_len = header_len
        self.log = Injection()

    def silent_mask(self, slots: np.ndarray) -> np.ndarray:
        if self.f.silence_at_s is None or self.f.silence_s <= 0:
            return np.zeros(len(slots), bool)
        t = (slots + 1) / self.rate_hz
        return (t > self.f.silence_at_s) & (t <= self.f.silence_at_s + self.f.silence_s)

    def apply(self, slots: np.ndarray, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Faults on (n, L) frame bytes, one row per frame and ``slots`` its sample slot.
        Returns (the rows to send, corrupted as drawn; the keep mask)."""
        n, length = frames.shape
        u = self._byte_rng.random((n, length))
        keep = np.asarray(self._drop_rng.random(n) >= self.f.drop_rate)
        silent = self.silent_mask(slots)
        self.log.silent += np.unique(slots[silent]).tolist()
        self.log.dropped += slots[~keep & ~silent].tolist()
        keep &= ~silent
        hit = (u < self.f.corrupt_rate) & keep[:, None]
        if hit.any():
            xor = (1 + np.floor(u / self.f.corrupt_rate * 255.0)).astype(np.uint8)
            frames = frames.copy()
            frames[hit] ^= xor[hit]
            self.log.corrupted += slots[hit.any(axis=1)].tolist()
            self.log.header_broken += slots[hit[:, :self.header_len].any(axis=1)].tolist()
            self.log.bytes_corrupted += int(hit.sum())
        self.log.sent += int(keep.sum())
        return frames[keep], keep

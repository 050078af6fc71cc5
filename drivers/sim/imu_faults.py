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
    invalid_rate: float = 0.0    # per sample: the frame's own status marks the gyros invalid
    nan_rate: float = 0.0        # per sample: gyro x is NaN (kvh1750 floats only)
    duplicate_rate: float = 0.0  # per sample: its frame(s) sent twice
    _map: tuple[list[int], np.ndarray] | None = field(default=None, init=False, repr=False,
                                                      compare=False)

    def __post_init__(self) -> None:
        self._map = _axis_map(self.axes)
        for name in ("corrupt_rate", "drop_rate", "invalid_rate", "nan_rate",
                     "duplicate_rate"):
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
    invalid: list[int] = field(default_factory=list)     # slots sent flagged or NaN
    duplicated: list[int] = field(default_factory=list)  # slots sent twice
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
        return {"sent": self.sent, "invalid": self.invalid, "duplicated": self.duplicated,
                "dropped": self.dropped, "corrupted": self.corrupted,
                "header_broken": self.header_broken, "silent": self.silent,
                "bytes_corrupted": self.bytes_corrupted,
                "stream_start_slot": self.stream_start_slot,
                "expected": self.expected()}


class Faulter:
    """Applies ImuFaults to (n, L) frame bytes and records them in an Injection."""

    def __init__(self, faults: ImuFaults, rate_hz: float, header_len: int,
                 protocol: str = "kvh1750") -> None:
        self.f = faults
        ss = np.random.SeedSequence(faults.seed)
        self._byte_rng, self._drop_rng = (np.random.default_rng(s) for s in ss.spawn(2))
        self._sample_rng = np.random.default_rng(ss.spawn(1)[0])
        self.protocol = protocol
        if faults.nan_rate > 0 and protocol != "kvh1750":
            raise UsageError(f"IMU fault nan_rate: {protocol} carries integers; NaN needs "
                             "kvh1750's floats")
        self.rate_hz = rate_hz
        self.header_len = header_len
        self.log = Injection()

    def silent_slots(self) -> tuple[int, int] | None:
        """The world slots [first, end) of the silence, or None (``silent_mask`` over
        the slots around its ends, so the two agree exactly)."""
        if self.f.silence_at_s is None or self.f.silence_s <= 0:
            return None
        ends = []
        for t_s in (self.f.silence_at_s, self.f.silence_at_s + self.f.silence_s):
            near = np.arange(max(int(t_s * self.rate_hz) - 3, 0),
                             int(t_s * self.rate_hz) + 4, dtype=np.int64)
            ends.append(near)
        first = ends[0][self.silent_mask(ends[0])]
        after = ends[1][~self.silent_mask(ends[1]) & (ends[1] > (first[0] if len(first)
                                                                  else -1))]
        if not len(first):
            return None
        return int(first[0]), int(after[0])

    def silent_mask(self, slots: np.ndarray) -> np.ndarray:
        if self.f.silence_at_s is None or self.f.silence_s <= 0:
            return np.zeros(len(slots), bool)
        t = (slots + 1) / self.rate_hz
        return (t > self.f.silence_at_s) & (t <= self.f.silence_at_s + self.f.silence_s)

    def apply(self, slots: np.ndarray, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Faults on (n, L) frame bytes, one row per frame and ``slots`` its sample slot.
        Returns (the rows to send, corrupted as drawn; the keep mask)."""
        n, length = frames.shape
        if not (self.f.corrupt_rate > 0 or self.f.drop_rate > 0):
            # nothing to draw for: the draws of these two streams only ever decide
            # corruptions and drops, so skipping them changes no byte
            silent = self.silent_mask(slots)
            if not silent.any():
                self.log.sent += n
                return frames, np.ones(n, bool)
            self.log.silent += np.unique(slots[silent]).tolist()
            self.log.sent += int(n - silent.sum())
            return frames[~silent], ~silent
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

    def bad_samples(self, slots: np.ndarray, frames: np.ndarray,
                    ids: np.ndarray | None = None
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """The device's own bad samples, with good checksums: flagged invalid, NaN, or
        sent twice. ``frames`` has one row per frame, ``slots`` its sample slot (three
        consecutive rows per slot for can-imu, whose ``ids`` the CRC needs). One draw
        per sample, so the result does not depend on the chunking."""
        f = self.f
        if not (f.invalid_rate > 0 or f.nan_rate > 0 or f.duplicate_rate > 0):
            return slots, frames, ids
        per = 3 if self.protocol == "can-imu" else 1
        sample_slots = slots[::per]
        u = self._sample_rng.random((len(sample_slots), 3))
        flag, nan, dup = u[:, 0] < f.invalid_rate, u[:, 1] < f.nan_rate, u[:, 2] < f.duplicate_rate
        frames = frames.copy()
        if flag.any() or nan.any():
            _patch(self.protocol, frames, np.repeat(flag | nan, per), np.repeat(flag, per),
                   np.repeat(nan, per), ids)
            self.log.invalid += sample_slots[flag | nan].tolist()
        if dup.any():
            self.log.duplicated += sample_slots[dup].tolist()
            samples = np.repeat(np.arange(len(sample_slots)), np.where(dup, 2, 1))
            order = (samples[:, None] * per + np.arange(per)).ravel()
            slots, frames = slots[order], frames[order]
            ids = ids[order] if ids is not None else None
        return slots, frames, ids


def _patch(protocol: str, frames: np.ndarray, rows: np.ndarray, flag: np.ndarray,
           nan: np.ndarray, ids: np.ndarray | None) -> None:
    """Mark the rows' samples invalid in their own fields and fix their checksums."""
    from drivers.imu.crc import crc32_mpeg2_rows

    if protocol == "kvh1750":
        frames[flag, 28] = 0x70                      # gyros x/y/z not valid, accels valid
        frames[nan, 4:8] = np.frombuffer(np.array(np.nan, ">f4").tobytes(), np.uint8)
        crc = crc32_mpeg2_rows(frames[rows, :32])
        frames[rows, 32:36] = crc.astype(">u4").view(np.uint8).reshape(-1, 4)
    elif protocol == "stim300":
        frames[flag, 10] = 0x01                      # gyro status: an error bit
        padded = np.zeros((int(rows.sum()), 36), np.uint8)
        padded[:, :34] = frames[rows, :34]
        frames[rows, 34:38] = crc32_mpeg2_rows(padded).astype(">u4").view(
            np.uint8).reshape(-1, 4)
    else:
        from drivers.imu.can_imu_codec import frame_crcs

        assert ids is not None
        frames[flag, 6] &= 0xFE                      # GyroValid (bit 48) cleared
        frames[rows, 7] = frame_crcs(ids[rows], frames[rows])
